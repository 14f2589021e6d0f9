"""The two ways a command ends in failure. The command line, and nothing else, turns them into its exit status
and a one-paragraph message (str() of the exception): BadInput 2, RunFailed 1."""

from __future__ import annotations


class BadInput(Exception):
    """The user's input is at fault (a file, an option, a backend that is not installed); nothing was commanded."""


class RunFailed(RuntimeError):
    """The robot or the run failed: a robot that does not answer, or a failure while the robot moved (it has been
    brought to rest first)."""


class Interrupted(RunFailed):
    """The run was interrupted (Ctrl-C, SIGTERM, SIGHUP; the robot brought to rest): a command that makes several
    runs (compare, paper) stops too."""
