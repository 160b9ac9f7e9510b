"""Policy building blocks so far: the image tokenizer (``backbones``) and Mamba (``mamba``)."""
