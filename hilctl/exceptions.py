"""The one error tree of hilctl.

::

    HilError
    +-- ProfileError (ValueError)          a profile failed validation; names field path and file
    +-- DriverError
    |   +-- DriverNotAvailableError (ImportError)   a bus/driver backend cannot be imported
    |   +-- DriverStateError                        a lifecycle method called in the wrong state
    |   +-- CommLossError (ConnectionError)         feedback timeout / sequence gap beyond limit
    |   +-- DriveFaultError                         a drive reported an EMCY fault
    |   +-- CredentialsError (PermissionError)      TLS credentials of the bus missing, unsafe or not creatable
    +-- RecorderError                               the recorder process failed or a log is unreadable
    +-- ExportError                                 a log cannot be exported as asked (no CAN, no pyarrow)
    +-- DeploymentError                             start/stop/status of background deployments
    |   +-- DeploymentIdError (ValueError)          an id that is not a deployment id (exit 1)
    |   +-- UnknownDeploymentError (LookupError)    no status file for that id (exit 1)
    |   +-- StatusFileError                         a status file is malformed or not ours (skipped)
    +-- ControllerStateError                        a controller method called out of order
    +-- CampaignError                               a sweep spec, case or claim is invalid, or a cluster is unreachable

Bad arguments to a function stay plain ``ValueError``/``TypeError``.
"""

from __future__ import annotations


class HilError(Exception):
    """Root of every error hilctl raises on purpose."""


class ProfileError(HilError, ValueError):
    """A profile is invalid; the message names the field path and the file."""


class DriverError(HilError):
    """A driver or bus failed."""


class DriverNotAvailableError(DriverError, ImportError):
    """A driver or bus backend is not installed or cannot be imported."""


class DriverStateError(DriverError):
    """A lifecycle method was called in a state that does not allow it."""


class CommLossError(DriverError, ConnectionError):
    """Feedback from a drive stopped or its sequence echo lags beyond the limit."""


class DriveFaultError(DriverError):
    """A drive reported a fault (EMCY)."""


class CredentialsError(DriverError, PermissionError):
    """The bus's TLS credentials are missing, readable by others, or cannot be created."""


class RecorderError(HilError):
    """The recorder failed, or an MCAP log cannot be read."""


class ExportError(HilError):
    """A log cannot be exported as asked: the data is not in it, or the format's extra is missing."""


class DeploymentError(HilError):
    """Starting, stopping or querying a background deployment failed."""


class DeploymentIdError(DeploymentError, ValueError):
    """A deployment id with a path separator or outside the id pattern: refused before any file access."""


class UnknownDeploymentError(DeploymentError, LookupError):
    """No deployment has that id (bad input, exit 1)."""


class StatusFileError(DeploymentError):
    """A status file is malformed, oversized, not a regular file or not owned by this user."""


class ControllerStateError(HilError):
    """A controller method was called out of order (e.g. ``advance`` before ``compute``)."""


class CampaignError(HilError):
    """A campaign cannot run as asked: bad sweep spec, case or claim data, or no cluster to run it on."""
