"""Recording, reading, replaying and analysing runs (MCAP bags and their run directories)."""
