"""What each rig process needs at its edges: bus and recorder set-up, stop signals, result files."""
