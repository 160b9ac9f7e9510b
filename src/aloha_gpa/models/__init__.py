"""Policy building blocks so far: image tokens (``backbones``), ``act``, ``ram``, ``mamba``."""
