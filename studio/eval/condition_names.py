"""The names of the evaluation's conditions (studio.eval.conditions says what each one does); here
apart, importing nothing, for the command line's parser."""

from __future__ import annotations

TERMED = ("semantic", "collision", "semantic+collision")  # `full` with some of the config's terms
GUIDED = ("init", "denoise", "full", "lookahead", *TERMED)
CONDITIONS = ("base", *GUIDED, "posthoc", "demodiffusion")
