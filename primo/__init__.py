"""primo: mocap to simulator-ready reference motion, MCP primitives, and a service for them."""

__version__ = "0.1.0"
