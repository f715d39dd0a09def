"""Traces, Rerun recordings, log layouts and bus-log replay."""
