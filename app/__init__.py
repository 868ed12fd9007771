"""The ZeroPose HTTP service: thin FastAPI routers over services over the ``zeropose`` library."""
