"""Simulators that speak the real protocols over real transports (TCP sockets, ptys)."""
