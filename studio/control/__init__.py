"""Closed-loop control: the guided planning step, episodes, the mode and noise look-aheads."""
