"""Offline design numerics of the model-based laws (no rclpy): ZOH discretisation and discrete LQR
(`lti`), the CFTOC's piecewise-affine subsystems (`pwa_cftoc`) and its explicit multi-parametric QP
solution (`mpqp`). Run when a law is built or a CFTOC table is solved, never inside a tick."""
