"""Policy building blocks: image tokens (``backbones``), ``act``, ``ram``, ``gpa``, ``mamba``."""
