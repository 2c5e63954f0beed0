"""Outputs: the versioned plan file, the waypoint CSV, the robot program, figures and the HTML report."""
