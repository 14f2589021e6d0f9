"""swmrctl: singularity-free trajectory tracking for steerable-wheeled mobile robots."""

__version__ = "0.1.0"
