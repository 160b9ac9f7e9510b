"""Evaluating chunk policies in the ALOHA suite: rollouts, the scripted oracle, results, speed."""
