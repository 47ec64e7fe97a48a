"""rosbag2 (Jazzy, version 9) MCAP bags: a crash-safe writer, a tolerant reader, recovery.

No rclpy here: the recorder node feeds ``BagWriter``; the dataset builder and the
bag CLI read with ``read_messages``; ``recover`` completes a bag a crash truncated.
"""

from rosbags.serde import SerdeError

from softarm_bag.mcapscan import BagError, ChannelRecord, DamagedChunk, McapScan, SchemaRecord
from softarm_bag.metadata import (
    METADATA_FILE,
    BagMetadata,
    BagWriteError,
    FileInfo,
    TopicInfo,
)
from softarm_bag.msgdefs import (
    UnknownTypeError,
    message_definition,
    type_hash,
    typestore,
    typestore_before,
)
from softarm_bag.reader import (
    DamagedBagError,
    DamagedBagWarning,
    RawMessage,
    TruncatedBagError,
    TruncatedBagWarning,
    bag_files,
    bag_topics,
    read_messages,
)
from softarm_bag.recover import RecoveryReport, recover
from softarm_bag.writer import BagWriter

#: custom_data key of the per-topic loss counts (JSON object: topic -> count).
LOST_MESSAGES_KEY = "softarm_lost_messages"
#: custom_data key of the arm's record (JSON: softarm_common.arm.arm_record).
ARM_CONFIG_KEY = "softarm_arm_config"
#: custom_data key of why the recorder ended the bag itself (a line; absent: it was stopped).
RECORDING_END_KEY = "softarm_recording_end"

__all__ = [
    "ARM_CONFIG_KEY",
    "LOST_MESSAGES_KEY",
    "METADATA_FILE",
    "RECORDING_END_KEY",
    "BagError",
    "BagMetadata",
    "BagWriteError",
    "BagWriter",
    "ChannelRecord",
    "DamagedBagError",
    "DamagedBagWarning",
    "DamagedChunk",
    "FileInfo",
    "McapScan",
    "RawMessage",
    "RecoveryReport",
    "SchemaRecord",
    "SerdeError",
    "TopicInfo",
    "TruncatedBagError",
    "TruncatedBagWarning",
    "UnknownTypeError",
    "bag_files",
    "bag_topics",
    "message_definition",
    "read_messages",
    "recover",
    "type_hash",
    "typestore",
    "typestore_before",
]
