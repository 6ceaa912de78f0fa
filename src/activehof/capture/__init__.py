"""Capture: the Sensor interface and a CPU ray-casting camera simulator."""

from activehof.capture.camera_sim import Lighting, SimulatedCamera
from activehof.capture.noise import DepthNoise
from activehof.capture.sensor import EmptyMaskError, Observation, Sensor, require_object_in_view

__all__ = ["DepthNoise", "EmptyMaskError", "Lighting", "Observation", "Sensor", "SimulatedCamera",
           "require_object_in_view"]
