"""The few parameters the simulated autopilots serve over MAVLink's parameter protocol, and the behaviour they set."""

from __future__ import annotations

MAV_PARAM_TYPE_REAL32 = 9


def autopilot_params(autopilot: str, system_id: int) -> dict[str, float]:
    """Name -> value, in the order PARAM_REQUEST_LIST sends them (the firmware's own names and units)."""
    if autopilot == "px4":
        return {"MAV_SYS_ID": float(system_id),
                "COM_OF_LOSS_T": 1.0,      # s: OFFBOARD needs a setpoint this recent, and is left after this long without
                "COM_DISARM_PRFLT": 10.0,  # s: armed on the ground without a take-off, then disarmed
                "MPC_XY_VEL_MAX": 2.0}     # m/s
    return {"SYSID_THISMAV": float(system_id),
            "GUID_TIMEOUT": 3.0,   # s: GUIDED velocity targets stop after this long without one
            "DISARM_DELAY": 10.0,  # s: armed on the ground without a take-off, then disarmed
            "WPNAV_SPEED": 200.0}  # cm/s


def setpoint_timeout_s(params: dict[str, float]) -> float:
    return params["COM_OF_LOSS_T"] if "COM_OF_LOSS_T" in params else params["GUID_TIMEOUT"]


def ground_disarm_delay_s(params: dict[str, float]) -> float:
    return params["COM_DISARM_PRFLT"] if "COM_DISARM_PRFLT" in params else params["DISARM_DELAY"]
