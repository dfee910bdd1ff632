"""Pure model functions: kinematics, membrane inventory, motion modes, fingers, torus, grasp, body."""
