"""Mesh processing (paper section 3.4): M_original fused or read, filtered against the layout, the
layout remeshed, and M_combined.
"""
