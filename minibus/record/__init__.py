"""Recordings: the MCAP format, the recorder process, proven replay."""
