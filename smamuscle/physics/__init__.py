"""The SMA physics: wires, bundles in MuJoCo, rigs and the physics plant.

``attach_bundle`` (:func:`smamuscle.physics.mjcf.attach_bundle`) is loaded on first use,
so that importing the MuJoCo-free parts (``smamuscle.physics.wire``) needs no MuJoCo.
"""
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .mjcf import attach_bundle as attach_bundle


def __getattr__(name: str):
    if name == "attach_bundle":
        from .mjcf import attach_bundle
        return attach_bundle
    raise AttributeError(f"module 'smamuscle.physics' has no attribute {name!r}")
