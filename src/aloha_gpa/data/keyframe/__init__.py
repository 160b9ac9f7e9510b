"""The keyframe family's data: Panda keyframe episodes, their recording, task folders and the
keyframe training sets (RVT's next-keyframe pairs)."""
