"""Running a scenario: offline, and as two processes over a bus (lockstep, realtime)."""
