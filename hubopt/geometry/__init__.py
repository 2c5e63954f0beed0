"""The part: loading meshes and clouds in the wheel frame, the face to grind, the shipped hub generator, the
sweep families and their strip frames, the segmentation, passes on the surface and samples of the face."""
