"""Bow gestures: gesture files (`script`) and run-time control handling (`controls`)."""
