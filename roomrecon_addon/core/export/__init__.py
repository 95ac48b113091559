"""Export (paper section 3.7): the planes reverted to light geometry with UVs, and reading exported
glTF back.
"""
