"""python-can plumbing: bus specs and the unixcan interface."""
