"""Synthetic scenes: a planar textured target seen by a moving RGB-D camera, with ground truth.

``config`` (the ``scene`` config kind), ``target`` (texture, template, features), ``motion``
(camera and object motions), ``render`` (the RGB-D renderer with defects), ``synth`` (a whole
Sequence from a config).
"""

from __future__ import annotations

from vscli.scene.config import DefectsConfig, SceneConfig
from vscli.scene.motion import CameraMotion, ObjectMotion, make_camera_motion, make_object_motion
from vscli.scene.render import RenderedFrame, Renderer
from vscli.scene.synth import Scene, build_scene, make_renderer, synthesise, synthesise_to
from vscli.scene.target import build_target

__all__ = [
    "CameraMotion",
    "DefectsConfig",
    "ObjectMotion",
    "RenderedFrame",
    "Renderer",
    "Scene",
    "SceneConfig",
    "build_scene",
    "build_target",
    "make_camera_motion",
    "make_object_motion",
    "make_renderer",
    "synthesise",
    "synthesise_to",
]
