"""What each reward stage of the ALOHA tasks means (the task files compute them)."""

from __future__ import annotations

from aloha_gpa.envs.suite import Stage

STAGES: dict[str, tuple[Stage, ...]] = {
    "transfer_cube": (
        Stage(1, "touch", "right finger touches the cube"),
        Stage(2, "lift", "right finger touches the cube, cube off the table"),
        Stage(3, "left_touch", "left finger touches the cube (transfer attempted)"),
        Stage(4, "transfer", "left finger touches the cube, cube off the table"),
    ),
    "insertion": (
        Stage(1, "grasp", "left finger on the socket and right finger on the peg"),
        Stage(2, "lift", "both grasped, neither object on the table"),
        Stage(3, "contact", "peg touches the socket, neither object on the table"),
        Stage(4, "insert", "peg touches the pin inside the socket"),
    ),
}
"""The stages of every task; a stage counts as reached when the episode's ``max_stage`` >= it."""
