"""Shared test set-up: one torch thread (two-core machines), headless GL via the package."""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")

import aloha_gpa  # noqa: F401  (selects EGL before anything imports mujoco)
