"""Tracking that a cluster can trust: logging that outlives its server (`pico_dist.tracking.outbox`), credentials for
a server that lets in only its users (`pico_dist.tracking.auth`)."""
