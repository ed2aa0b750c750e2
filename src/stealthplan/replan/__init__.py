"""Re-planning: the warm session (``session``) and the in-flight procedure (``inflight``)."""
