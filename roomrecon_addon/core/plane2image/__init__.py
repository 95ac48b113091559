"""Plane2Image (paper section 3.7) without a renderer: each plane's orthographic camera and bake
quad.
"""
