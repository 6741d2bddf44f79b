"""The MPC: vehicle dynamics, the Gauss-Newton SQP controller, potential providers (NPField,
grid, none), the safety filter and the reference along the global path."""
