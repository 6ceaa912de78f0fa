"""The planner as a gRPC service for a robot stack (``activehof serve``; docs/serve.md).

:mod:`~activehof.serve.protocol` (the shipped ``planner.proto`` and its messages),
:mod:`~activehof.serve.sessions` (episodes driven by the robot's observations, the shared model,
limits) and :mod:`~activehof.serve.server` (gRPC). The client is :mod:`activehof.client`.
Needs ``pip install 'activehof[serve]'`` (grpcio, protobuf).
"""

from activehof.serve.protocol import PROTOCOL_VERSION

__all__ = ["PROTOCOL_VERSION"]
