"""rosbag2 bags with MCAP storage, written and read vectorised (no ROS import).

- ``BagWriter``: write a bag from numpy columns (offline) or raw CDR messages (live recording).
- ``read_bag``, ``iter_windows``, ``bag_topics``, ``bag_info``, ``BagReader``: read topics as
  numpy columns (``msgs_adapters.cdr`` keys plus ``log_time_ns``).
- ``recover``: make the bag of a killed recorder readable again (``windcomp recover BAG``).
- ``format_info``: ``bag_info``'s summary as ``windcomp info BAG`` prints it.
"""

import importlib

# Each name is imported from its module on first use (PEP 562): a command that only reads and
# writes bags does not pay for recover and the info summary.
_WHERE = {
    'format_info': 'info',
    'BagError': 'errors',
    'BagWriteError': 'errors',
    'MetadataError': 'errors',
    'BagReader': 'reader',
    'DamagedChunk': 'reader',
    'Window': 'reader',
    'bag_info': 'reader',
    'bag_topics': 'reader',
    'iter_windows': 'reader',
    'read_bag': 'reader',
    'RecoveryReport': 'recover',
    'recover': 'recover',
    'BagTopic': 'writer',
    'BagWriter': 'writer',
    'remove_failed_output': 'writer',
}


def __getattr__(name: str) -> object:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    value = getattr(importlib.import_module(f'.{module}', __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))


__all__ = [
    'BagError',
    'BagWriteError',
    'BagReader',
    'BagTopic',
    'BagWriter',
    'DamagedChunk',
    'MetadataError',
    'RecoveryReport',
    'Window',
    'bag_info',
    'bag_topics',
    'format_info',
    'iter_windows',
    'read_bag',
    'recover',
    'remove_failed_output',
]
