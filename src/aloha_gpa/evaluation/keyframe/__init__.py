"""Evaluating keyframe policies in the Panda suite: rollouts, the oracle and the label ceiling,
the offline metric and speed."""
