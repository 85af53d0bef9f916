"""One exception root for everything a user can cause, with documented exit codes.

The CLI turns any :class:`DodgelabError` into one red line on stderr and exits with
``err.exit_code``. Exit codes (also in the README):

====  =======================================================
 0    success
 1    internal error (a bug: please report it)
 2    usage error (bad option or argument)
 3    input not found
 4    not a recording / unknown format
 5    recording damaged (truncated, corrupt chunk) and ``--strict`` set,
      or nothing at all could be recovered
 6    a required role (topic) is missing
 7    unknown or unsupported encoding, or data inconsistent with its header
 8    malformed config, scenario or suite file
 9    a run completed but some trials failed (batch commands)
====  =======================================================
"""

from __future__ import annotations


class DodgelabError(Exception):
    """Root of every error a user can cause. ``str(err)`` is one line: what and what to do."""

    exit_code: int = 1


class UsageError(DodgelabError):
    exit_code = 2


class InputNotFoundError(DodgelabError):
    exit_code = 3


class NotARecordingError(DodgelabError):
    exit_code = 4


class DamagedRecordingError(DodgelabError):
    exit_code = 5


class MissingRoleError(DodgelabError):
    exit_code = 6


class EncodingError(DodgelabError):
    exit_code = 7


class ConfigError(DodgelabError):
    exit_code = 8


class TrialsFailedError(DodgelabError):
    exit_code = 9
