"""canhil shared infrastructure: bus specs, DBC codec, scheduler, scenarios, Rerun logging, CLI."""
