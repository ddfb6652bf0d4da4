"""The deployment daemon: loop pacing, realtime setup, lifecycle and the fixed-rate control loop."""
