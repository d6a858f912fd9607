"""One module per ``rins-host`` subcommand (see ``host_tools.cli``)."""

from host_tools.canbus.imports import block_mf4_support


def prepare_process_imports(argv: list[str]) -> None:
    """At the start of a ``rins-host`` process, before any command module is imported: a
    command line that names no ``.mf4`` file never imports asammdf and pandas (python-can
    would, about 0.3 s of start-up; ``canbus.imports``). Every log a command reads or
    writes is named on its command line."""
    if not any(arg.lower().endswith(".mf4") for arg in argv):
        block_mf4_support()
