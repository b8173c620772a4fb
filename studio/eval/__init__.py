"""The evaluation suite: `omniguide eval` runs the paper's experiments in closed loop."""
