"""What training a keyframe policy needs beyond the shared trainer: the keyframe grasp detector."""
