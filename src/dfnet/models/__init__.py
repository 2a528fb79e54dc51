"""Models with parameters: NeRF-H fields (``nerfh``) and DFNet (``dfnet``)."""
