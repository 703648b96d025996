"""Simulated multi-body scenes with ground truth (used by tests, benchmarks and the demo)."""

from bgrerun.synth.scene import (
    NOISE_TIERS,
    BodyMotion,
    CameraMotion,
    NoiseModel,
    Scene,
    SceneTruth,
    reconstruct,
    write_scene,
)

__all__ = [
    "NOISE_TIERS",
    "BodyMotion",
    "CameraMotion",
    "NoiseModel",
    "Scene",
    "SceneTruth",
    "reconstruct",
    "write_scene",
]
