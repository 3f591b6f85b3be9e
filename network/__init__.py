"""BEV-DWPVO front end (PyTorch only): one module per stage of the paper."""
