"""The validation suite behind ``psm validate``: the only layer that puts the analytic
model, Pinocchio and PyBullet side by side."""
