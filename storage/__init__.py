"""fluxprobe storage layer (see docs/architecture.md)."""
