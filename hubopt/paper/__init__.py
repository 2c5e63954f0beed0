"""What exists only to reproduce and compare with the paper: its single-path dwell NLP (Eq. 5-7) with the
SLSQP baseline, and the straight-strip test case."""
