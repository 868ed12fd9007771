import socket

import pytest


@pytest.fixture(autouse=True)
def no_network(monkeypatch):
    """Every neural test fails on any attempt to reach the network (weights come from files)."""

    def refuse(*args, **kwargs):
        raise AssertionError(f"network access attempted: {args}")

    monkeypatch.setattr(socket.socket, "connect", refuse)
    monkeypatch.setattr(socket, "getaddrinfo", refuse)
