"""Running a robot: the supervisor, its child processes, one-process runs, the clock, security."""
