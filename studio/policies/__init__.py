"""Policies behind the core's FlowPolicy protocol."""

from studio.policies.network import (
    ARCHITECTURES,
    BasePolicy,
    ChunkTransformer,
    FlowMatchingMLP,
    NetworkShape,
    TransformerShape,
    build_network,
)

__all__ = [
    "ARCHITECTURES",
    "BasePolicy",
    "ChunkTransformer",
    "FlowMatchingMLP",
    "NetworkShape",
    "TransformerShape",
    "build_network",
]
