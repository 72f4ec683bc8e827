"""Grasping: parallel-jaw candidates from scanned points and a learned SE(3) grasp energy.

- ``candidates``: grasp candidates around an object's fitted box (pure numpy; the ROS node's targets).
- ``dataset``: per-instance grasp data (dense good grasps, verified bad ones), split by instance.
- ``model`` / ``train`` / ``checkpoint``: the energy network E_θ(P_o, H, σ) trained by denoising
  score matching on SE(3) (Urain et al. 2023), ``m2diffuser-train-grasp``.
- ``evaluate``: ROC AUC of good vs bad grasps and gradient descent from perturbed poses.

Importing this package is cheap: torch loads only with the modules that need it.
"""
