"""What the LeRobotDataset writer (``data.lerobot.export``) and reader (``data.lerobot.dataset``) share."""

CODEBASE_VERSION = "v3.0"
TASK_SENTENCES = {
    "transfer_cube": "Pick up the cube with the right arm and hand it over to the left arm.",
    "insertion": "Grasp the socket with the left arm and the peg with the right arm, "
    "then insert the peg into the socket in mid-air.",
}
"""ALOHA recordings hold no task description: the sentence each task is exported with."""


def video_key(camera: str) -> str:
    """The LeRobot feature name of a camera."""
    return f"observation.images.{camera}"
