"""Texturing (paper section 3.6, after MVS-Texturing): view candidates per face, data costs,
and the MRF view selection."""
