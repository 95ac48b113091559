"""The capture simulator: synthetic rooms with exact ground truth, captured like a phone would.

Everything here is numpy; the Blender side (roomrecon_addon.blender.simulation) renders the
frames with Cycles from what these modules compute.
"""
