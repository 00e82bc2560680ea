"""The rig wire protocol (docs/protocol.md): serial framing, messages, scaling and the CAN mapping
(classic and FD).

Both ends (host drivers and the emulated firmware) use this package and nothing else to speak
to each other. It sits below `drivers/` and `mock_hw/` and imports only `rigcore`.
"""
from .can_map import CAN_BITRATE, CAN_CLASSIC, CAN_FD, CanDecoder, CanId, CanMapping, encode_can, load_dbc
from .fec import RS_FEC, FecDecoder
from .framing import COBS_CRC, DELIMITER, ByteFraming, Frame, FrameDecoder, decode_frame, encode
from .messages import (
    COMMANDS,
    N_DISCS,
    PROTOCOL_VERSION,
    ROW_DTYPE,
    Ack,
    ErrorCode,
    Fault,
    Heartbeat,
    Hello,
    Info,
    Message,
    MsgType,
    Nak,
    Samples,
    SetSpeed,
    StartStream,
    State,
    Status,
    StopStream,
    error_meaning,
    fault_names,
)
from .scaling import (
    ACCEL_COUNTS_MAX,
    ENCODER_CPR_MAX,
    accel_to_counts,
    angle_to_counts,
    counts_to_accel,
    counts_to_angle,
    time_to_us,
)

__all__ = [
    "CAN_BITRATE", "CAN_CLASSIC", "CAN_FD", "CanDecoder", "CanId", "CanMapping", "encode_can", "load_dbc",
    "COBS_CRC", "DELIMITER", "ByteFraming", "Frame", "FrameDecoder", "decode_frame", "encode", "RS_FEC", "FecDecoder",
    "COMMANDS", "N_DISCS", "PROTOCOL_VERSION", "ROW_DTYPE",
    "Ack", "ErrorCode", "Fault", "Heartbeat", "Hello", "Info", "Message", "MsgType", "Nak",
    "Samples", "SetSpeed", "StartStream", "State", "Status", "StopStream",
    "error_meaning", "fault_names",
    "ACCEL_COUNTS_MAX", "ENCODER_CPR_MAX",
    "accel_to_counts", "angle_to_counts", "counts_to_accel", "counts_to_angle", "time_to_us",
]
