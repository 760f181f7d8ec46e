"""fluxprobe drivers layer (see docs/architecture.md)."""
