"""Driver abstraction and real transports (installed as ``hilctl.drivers``)."""
