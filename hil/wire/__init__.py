"""The protocol edge: DBC codec, frame values, the drive protocol(s)."""
