"""`omniguide studio`: serve the guidance studio on http://127.0.0.1:8080."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path
from typing import Any

from studio import paths


def load_any_policy(spec: str | None) -> Any:
    """A checkpoint of ours (a path, default the bundled one) or `package.module:factory`."""
    if spec and ":" in spec and not Path(spec).exists():
        module_name, _, factory = spec.partition(":")
        try:
            module = importlib.import_module(module_name)
        except ImportError as error:
            raise ValueError(f"--policy {spec}: cannot import {module_name!r} ({error})") from None
        make = getattr(module, factory, None)
        if make is None:
            raise ValueError(f"--policy {spec}: {module_name} has no {factory!r}")
        policy = make()
        for needed in ("velocity", "spec", "prepare"):
            if not hasattr(policy, needed):
                raise ValueError(f"--policy {spec}: the policy lacks {needed!r} (see FlowPolicy)")
        return policy
    from studio.policies.checkpoint import load_policy

    return load_policy(spec)


def policy_label(spec: str | None) -> str:
    """What the page calls the policy `--policy spec` loads: a checkpoint's file name, or the
    factory as given."""
    if spec and ":" in spec and not Path(spec).exists():
        return spec
    if spec:
        return Path(spec).name
    from studio.policies.checkpoint import BUNDLED

    return f"{BUNDLED.name} (bundled)"


def policy_file(spec: str | None) -> Path | None:
    """The checkpoint file `--policy spec` loads (the bundled one by default); None for a
    factory."""
    if spec and ":" in spec and not Path(spec).exists():
        return None
    if spec:
        return Path(spec)
    from studio.policies.checkpoint import BUNDLED

    return BUNDLED


def on_device(policy: Any, spec: str | None, device: str) -> Any:
    """The policy moved to `device` (BasePolicy.to); a CPU run leaves it as it is."""
    if device == "cpu":
        return policy
    move = getattr(policy, "to", None)
    if move is None:
        raise ValueError(f"--policy {spec}: --device {device} needs a policy with .to(device)")
    return move(device)


def main(
    host: str,
    port: int,
    scene: str | None,
    seed: int | None,
    cloud: str | None,
    policy: str | None,
    session: str | None,
    device: str = "cpu",
) -> int:
    import viser

    from studio.app.app import StudioApp

    if host not in ("127.0.0.1", "localhost", "::1"):
        print(
            f"omniguide studio: serving on {host}: the studio has no authentication; "
            "anyone who can reach this address can drive it",
            file=sys.stderr,
        )
    chosen = on_device(load_any_policy(policy), policy, device)
    server = viser.ViserServer(host=host, port=port, label="OmniGuide Studio")
    app = StudioApp(
        server,
        chosen,
        scene,
        seed,
        cloud,
        session or paths.session_file(),
        device,
        policy_label(policy),
        policy_file(policy),
        restore_policy=policy is None,  # a saved choice, unless --policy names one
    )
    print(f"OmniGuide Studio on http://{host}:{server.get_port()} (Ctrl+C stops it)")
    try:
        server.sleep_forever()
    except KeyboardInterrupt:
        pass
    finally:
        app.close()
        server.stop()
    return 0
