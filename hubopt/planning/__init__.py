"""The optimisers on the contact and removal model: cross profiles, feed limits, pass spacing and dwell
(greedy and global NLPs), ring levels, and the sequencing of the sub-regions."""
