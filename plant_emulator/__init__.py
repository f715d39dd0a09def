"""The emulated servo drive and its mechanics (friction, spring, inertia)."""
