"""Where the package's configuration files are: the source tree's, else the installed share."""

from pathlib import Path


def config_dir() -> Path:
    """Return ``config/`` of the source tree, else ``share/lpv_ident/config`` of the install."""
    source = Path(__file__).resolve().parents[2] / 'config'
    if source.is_dir():
        return source
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory('lpv_ident')) / 'config'
    except (ImportError, LookupError, OSError, ValueError):
        return source   # not found either way: the caller reports the missing file
