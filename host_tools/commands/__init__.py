"""One module per ``rins-host`` subcommand (see ``host_tools.cli``)."""

from host_tools.canbus.imports import import_can_without_mf4


def prepare_imports(argv: list[str]) -> None:
    """Before any command module is imported: a command line that names no ``.mf4`` file
    gets python-can without asammdf and pandas (``canbus.imports``; about 0.3 s of
    start-up). Every log a command reads or writes is named on its command line."""
    if not any(arg.lower().endswith(".mf4") for arg in argv):
        import_can_without_mf4()
