"""Wire messages, the msgpack codec and the G1 CRC32.

- :mod:`ddc.schemas.messages`: ``LowCmd``, ``LowState`` (unitree_hg, struct-of-arrays over 35 motor
  slots), ``SimTruth``, ``Episode`` and the batched ``LowCmdBatch``, ``LowStateBatch``, ``SimTruthBatch``.
- :mod:`ddc.schemas.codec`: ``encode`` / ``decode`` for every registered message; ``SchemaError``.
- :mod:`ddc.schemas.crc`: the CRC32 the robot checks, over the packed C-struct image.
- :mod:`ddc.schemas.spec`: field helpers, the ``Message`` base and ``register_message`` for new types.

Importing does nothing beyond defining classes (no I/O; CRC tables are built on first use).
"""

from ddc.schemas import (
    score,  # noqa: F401  (registers ScoreJob, ScoreLease, ScoreResult, ScoreHeartbeat)
    train,  # noqa: F401  (registers RolloutChunk, PolicyWeights)
)
from ddc.schemas.codec import decode, encode
from ddc.schemas.crc import (
    LOWCMD_IMAGE_SIZE,
    LOWSTATE_IMAGE_SIZE,
    crc32_words,
    crc32_words_batch,
    crc_ok,
    lowcmd_crc,
    lowcmd_image,
    lowstate_crc,
    lowstate_image,
    pack_lowcmd,
    pack_lowstate,
    with_crc,
)
from ddc.schemas.messages import (
    NQ,
    NUM_CRITIC_BODIES,
    NUM_DOF,
    NUM_KEYPOINTS,
    NUM_MOTORS,
    NV,
    OPERATOR_ACTIONS,
    SCHEMA_VERSION,
    ControlStatus,
    Episode,
    LowCmd,
    LowCmdBatch,
    LowState,
    LowStateBatch,
    Operator,
    SimStatus,
    SimTruth,
    SimTruthBatch,
)
from ddc.schemas.spec import (
    MESSAGE_TYPES,
    QUAT_NORM_TOL,
    Message,
    MessageBatch,
    SchemaError,
    array_map_spec,
    array_spec,
    bool_spec,
    bytes_spec,
    float_spec,
    frozen_zeros,
    int_spec,
    register_message,
    str_seq_spec,
    str_spec,
    validate,
)

__all__ = [
    "LOWCMD_IMAGE_SIZE",
    "LOWSTATE_IMAGE_SIZE",
    "MESSAGE_TYPES",
    "NQ",
    "NUM_CRITIC_BODIES",
    "NUM_DOF",
    "NUM_KEYPOINTS",
    "NUM_MOTORS",
    "NV",
    "OPERATOR_ACTIONS",
    "QUAT_NORM_TOL",
    "SCHEMA_VERSION",
    "ControlStatus",
    "Episode",
    "LowCmd",
    "LowCmdBatch",
    "LowState",
    "LowStateBatch",
    "Message",
    "MessageBatch",
    "Operator",
    "SchemaError",
    "SimStatus",
    "SimTruth",
    "SimTruthBatch",
    "array_map_spec",
    "array_spec",
    "bool_spec",
    "bytes_spec",
    "crc32_words",
    "crc32_words_batch",
    "crc_ok",
    "decode",
    "encode",
    "float_spec",
    "frozen_zeros",
    "int_spec",
    "lowcmd_crc",
    "lowcmd_image",
    "lowstate_crc",
    "lowstate_image",
    "pack_lowcmd",
    "pack_lowstate",
    "register_message",
    "str_seq_spec",
    "str_spec",
    "validate",
    "with_crc",
]
