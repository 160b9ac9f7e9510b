"""What training a chunk policy needs beyond the shared trainer: GPA's grasp-detector pretraining."""
