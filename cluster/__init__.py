"""Where independent tasks run: in this process, on worker processes of this machine, or on a
Dask distributed cluster (docs/cluster.md), through one code path."""
from .backend import INSTALL_HINT, Pool, Where, connect
from .options import add_arguments, where_from_args
from .tasks import Done, Failed, Task, TasksFailed, run_tasks, values

__all__ = ["INSTALL_HINT", "Pool", "Where", "connect", "add_arguments", "where_from_args", "Done", "Failed", "Task",
           "TasksFailed", "run_tasks", "values"]
