"""Generator defaults the command line shows in its help: here, apart from the heavy scaling module."""
LUT_SUB = 6  # LUT cells per membership-function interval, both axes (even: the MF midlines are grid lines)
LUT_WORD = 16  # LUT entry storage: int16 (37 x 37 nodes = 2,738 B) or 32
