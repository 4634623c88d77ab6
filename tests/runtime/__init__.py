"""The agent on real links (serial, TCP, UDP) and its link options."""
