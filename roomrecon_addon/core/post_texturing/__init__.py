"""Post-texturing (paper section 3.8): ImageMode inpainting of untextured plane pixels, and
SampleMode tiling of a sample over a plane. numpy images in and out, row 0 at the top."""
