"""The robot's motion: the trajectory of the whole plan (waypoints, landings, lifts, time parameterisation)
and the feed refinement over the whole face."""
