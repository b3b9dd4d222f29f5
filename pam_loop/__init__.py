"""The realtime control loop in one process (read -> update -> write by direct calls) and its guard."""
