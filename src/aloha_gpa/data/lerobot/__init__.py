"""LeRobot interop: export our episodes as a LeRobot v3 dataset and read one back for training."""
