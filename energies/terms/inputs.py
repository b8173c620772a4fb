"""What a term's build reads besides its own config entry: the scene's field and robot facts."""

from __future__ import annotations

from dataclasses import dataclass

from energies.field import DistanceField


@dataclass(frozen=True)
class BuildInputs:
    """field: the scene's distance field (energies.config.build_field) for terms that repel from
    obstacles; support_height: the table top's z for a support plane whose height is null;
    sphere_links: the link of each sphere the decoder makes (None: the Panda's 61)."""

    field: DistanceField
    support_height: float | None = None
    sphere_links: tuple[str, ...] | None = None
