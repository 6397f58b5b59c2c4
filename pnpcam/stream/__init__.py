"""Streaming G-code to a controller over a serial port (GRBL character counting, and
ok-per-line with optional line numbers and checksums for Marlin/Klipper)."""
