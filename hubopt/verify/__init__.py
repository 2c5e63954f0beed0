"""Verification of a plan: the removal simulator that replays the executed trajectory over the face."""
