"""The physics: the tool's contact with the part (frames, disc elements, h(F), pressure) and the removal it
causes (Preston rate, footprints, removal-rate matrices), in numpy and CasADi; the depth figures.
Knows only the process parameters."""
