"""The texturing methods the paper compares against that are not MVS-Texturing: colour map
optimisation and PlaneOpt.
"""
