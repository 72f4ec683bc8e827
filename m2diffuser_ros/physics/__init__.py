"""Physics-checked grasp and placement success in MuJoCo (the paper's Isaac Sim protocol on a CPU).

- ``scene``: what is simulated (static boxes and meshes, the target object as a free body, or the
  held object at its in-hand transform), built from a layout's geometry, not from the scan.
- ``mjcf``: the robot from our URDF plus the scene as one MJCF model.
- ``replay``: the planned trajectory re-timed as the node publishes it, sampled at the control rate.
- ``protocols``: replay with position controllers and contact recording, then the grasp protocol
  (close, lift 10 cm, drift <= 2 cm / 15 deg) or the placement protocol (open, settle 600 steps,
  overlap >= 0.5, at rest, on the support).
- ``check``: one benchmark case + trajectory -> physics verdict (``m2diffuser-eval --physics``).
- ``render``: PNG strips (MuJoCo offscreen through EGL / OSMesa, else a matplotlib fallback).
"""

from .config import PhysicsConfig

__all__ = ["PhysicsConfig"]
