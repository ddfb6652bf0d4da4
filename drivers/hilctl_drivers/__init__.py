"""Driver abstraction and real transports (installed as ``hilctl_drivers``)."""
