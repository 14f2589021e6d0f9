"""`python -m swmrctl` is `swmrctl`."""

from .cli import main

main()
