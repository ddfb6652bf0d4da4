"""The MuJoCo virtual arm: plant model and emulated joint-drive firmware (installed as ``hilctl_sim``)."""
