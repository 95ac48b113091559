"""The pipeline itself: its step list, report sections, timings, and how work runs (threads,
background work, modules loaded on first use).
"""
