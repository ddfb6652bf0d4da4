"""Cycle recording: fixed-size records -> shared-memory ring -> writer process -> MCAP."""
