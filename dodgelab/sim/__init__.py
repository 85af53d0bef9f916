"""Closed-loop replay: the UAV model and the replay engine."""
