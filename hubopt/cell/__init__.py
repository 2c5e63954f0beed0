"""The robot cell: the arm that runs the program, where the wheel sits, and whether every waypoint is reached."""
