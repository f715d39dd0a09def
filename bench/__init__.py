"""Benchmarks of the rig: each module has a ``main()`` that prints its figures."""
