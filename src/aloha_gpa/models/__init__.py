"""Policy building blocks. So far: the Mamba selective scan and mixer (``models.mamba``)."""
