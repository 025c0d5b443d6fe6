"""rosbag2 bags with MCAP storage, written and read vectorised (no ROS import).

- ``BagWriter``: write a bag from numpy columns (offline) or raw CDR messages (live recording).
- ``read_bag``, ``iter_windows``, ``bag_topics``, ``bag_info``, ``BagReader``: read topics as
  numpy columns (``msgs_adapters.cdr`` keys plus ``log_time_ns``).
- ``recover``: make the bag of a killed recorder readable again (``windcomp recover BAG``).
- ``main_info``: ``windcomp info BAG``, the ``ros2 bag info`` equivalent.
"""

from .cli import add_info_arguments, main_info
from .errors import BagError, BagWriteError
from .reader import BagReader, DamagedChunk, Window, bag_info, bag_topics, iter_windows, read_bag
from .recover import RecoveryReport, add_recover_arguments, main_recover, recover
from .writer import BagTopic, BagWriter, remove_failed_output

__all__ = [
    'BagError',
    'BagWriteError',
    'BagReader',
    'BagTopic',
    'BagWriter',
    'DamagedChunk',
    'RecoveryReport',
    'Window',
    'add_info_arguments',
    'add_recover_arguments',
    'bag_info',
    'bag_topics',
    'iter_windows',
    'main_info',
    'main_recover',
    'read_bag',
    'recover',
    'remove_failed_output',
]
