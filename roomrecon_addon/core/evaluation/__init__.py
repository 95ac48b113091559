"""The paper's section 4 metrics and the plane-to-plane evaluation against a simulated room's
ground truth.
"""
