"""Error classes. A `UserError` is a mistake in what the user gave us (a file, an option, a
port): the `rig` command prints it as one line and exits with status 2 (or the class's
`exit_status`), never a traceback."""


class UserError(Exception):
    """Bad input from the user: reported as one line, exit status 2."""

    exit_status = 2


class SceneError(UserError):
    """A scene file that cannot be loaded; the message names the file and the key."""


class LogFormatError(UserError):
    """An HDF5 log that is missing, corrupt, or not in the documented layout."""


class LinkError(UserError):
    """A port or bus that does not exist, is busy, or was lost."""


class RigRefused(UserError):
    """A command the rig (or the driver, on the rig's behalf) refuses: e.g. a speed beyond its limit."""


class StorageFull(UserError):
    """The output's file system (or the process's file size limit) has no room for the next
    write: writing stopped before it, so the file keeps everything written until then."""


class ProtocolError(Exception):
    """A frame that cannot be decoded (bad COBS, bad CRC, short, unknown type). Counted and dropped."""


class LogLost(UserError):
    """A log's path no longer names the file its writer wrote (another program moved, replaced
    or removed it while it was written): the run's rows are not where the user will look."""

    exit_status = 4
