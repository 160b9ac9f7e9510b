"""The chunk family's policies: ACT, its RAM and GPA variants, and the inference wrapper."""
