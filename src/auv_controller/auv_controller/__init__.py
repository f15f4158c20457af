"""Disturbance observer, outer-loop tracking and guidance on SE(3); the closed-loop mission runner."""
