"""What a scene asks of the wire, checked before an emulator serves it: every value the rig
reports (INFO) or streams (SAMPLES) must fit its field on the link (docs/protocol.md), so that
the emulator never clips or wraps a value without saying so. The one clipping left is the
rig's full scale, which the firmware flags (ACCEL_SATURATED)."""
from __future__ import annotations

from rigcore.errors import SceneError
from rigcore.riginfo import RigInfo
from wire import ACCEL_COUNTS_MAX, ENCODER_CPR_MAX, Info, encode, encode_can
from wire.can_map import ENCODER_MAX_CPR, RATE_MAX_RAD_S

STRING_BYTES_MAX = 255
"""INFO's serial number and firmware version carry a one-byte length."""


def check_fits_wire(scene, info: RigInfo, can: bool) -> None:
    """SceneError naming the scene file and the [rig] key whose value the link cannot carry."""

    def fail(key: str, what: str) -> SceneError:
        return SceneError(f"{scene.path}: [rig] {key}: {what}")

    lsb, fs = info.accel_lsb_m_s2, info.accel_full_scale_m_s2
    if fs / lsb > ACCEL_COUNTS_MAX:
        raise fail("accel_lsb_m_s2", f"a full scale of {fs:g} m/s^2 is {fs / lsb:.4g} counts of {lsb:g} m/s^2, "
                                     f"more than the wire's int32 carries ({ACCEL_COUNTS_MAX}): make it at least "
                                     f"{fs / ACCEL_COUNTS_MAX:.4g} or lower accel_full_scale_m_s2")
    cpr_max, link = (ENCODER_MAX_CPR, "CAN (u16 counts)") if can else (ENCODER_CPR_MAX, "the serial link (u32)")
    if info.encoder_cpr > cpr_max:
        raise fail("encoder_cpr", f"{info.encoder_cpr} counts per revolution: {link} carries at most {cpr_max}")
    if len(info.serial_number.encode("utf-8")) > STRING_BYTES_MAX:
        raise fail("serial_number", f"{len(info.serial_number.encode('utf-8'))} bytes: INFO carries at most "
                                    f"{STRING_BYTES_MAX}")
    if can:
        ripple = max(d.ripple_fraction for d in scene.discs)
        fastest = info.max_rate_rad_s * (1.0 + ripple)
        if fastest > RATE_MAX_RAD_S:
            raise fail("max_rate_rad_s", f"discs up to {fastest:g} rad/s (with their ripple): CAN carries rates "
                                         f"up to +-{RATE_MAX_RAD_S:g} rad/s")
    try:
        encode_can(Info(0, info), 0) if can else encode(Info(0, info), 0)
    except (ValueError, OverflowError) as exc:  # struct.error is a ValueError
        raise SceneError(f"{scene.path}: [rig]: the rig's description does not fit its INFO reply ({exc})") from None
