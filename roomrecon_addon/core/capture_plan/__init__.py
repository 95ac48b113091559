"""Texture image acquisition (paper section 3.5): blurriness and C_sampled, the capture plan, and
the photos assigned to it (C_recaptured).
"""
