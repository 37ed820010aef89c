"""windcli streams -> an ArduPilot 4.x DataFlash log, as ArduCopter/ArduPlane would write it.

Maps whichever of these streams a simulated flight has (flight.py conventions, SI) onto the
4.x message layouts (FORMATS.md section 1), converting to the logged units:

======== ======== ==========================================================
stream   message  conversion
======== ======== ==========================================================
imu      IMU      rad/s, m/s^2 as they are
gps      GPS      lat/lon deg, alt m, Spd/GCrs from vel_n/e, VZ = vel_d (down),
                  GWk/GMS from the UTC epoch (leap seconds added)
attitude ATT      rad -> deg (yaw 0..360)
mag      MAG      gauss -> mGauss
baro     BARO     m, Pa, degC
motors   RCOU     pwm_1.. (us)
battery  BAT      V, A; consumed mAh and energy integrated
airspeed ARSP     m/s, Pa
air_angles AOA    rad -> deg (AOA, SSA)
======== ======== ==========================================================
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from windcli.geometry import GPS_EPOCH_UNIX, gps_leap_seconds
from windcli.sim.writers.dataflash import DataFlashWriter


def _us(t) -> np.ndarray:
    return np.round(np.asarray(t, dtype=np.float64) * 1e6).astype(np.int64)


def _col(s: Mapping, name: str, default: float) -> np.ndarray | float:
    return s[name] if name in s else default


def write_ardupilot_bin(
    path: str | os.PathLike,
    streams: Mapping[str, Mapping[str, np.ndarray]],
    params: Mapping[str, float] | None = None,
    firmware: str = "ArduCopter V4.5.7 (windcli simulation)",
    utc_epoch: float | None = None,
    notes: list[str] | None = None,
) -> Path:
    """Write the streams as a DataFlash ``.bin`` (with FMT/FMTU/UNIT/MULT, PARM, MSG).

    Parameters
    ----------
    path
        Output file (written atomically).
    streams
        Stream name -> {column: array}, ``t`` in s since boot.
    params
        Parameters written as PARM records.
    firmware
        The MSG text naming the vehicle firmware (``ArduCopter ...``/``ArduPlane ...``: the
        reader takes the vehicle type from it).
    utc_epoch
        Unix time (s) of ``t = 0``, for the GPS week and time of week; required with ``gps``.
    notes
        Extra MSG texts (ArduPilot has no parameter for, say, the vehicle mass).
    """
    w = DataFlashWriter()
    t0 = min(float(s["t"][0]) for s in streams.values() if len(s["t"]))
    w.add_format("MSG", "QZ", "TimeUS,Message")
    texts = [firmware, *(notes or [])]
    w.add_messages("MSG", TimeUS=[_us(t0)] * len(texts), Message=texts)
    if "imu" in streams:
        s = streams["imu"]
        hz = int(round((len(s["t"]) - 1) / max(s["t"][-1] - s["t"][0], 1e-9)))
        w.add_format(
            "IMU",
            "QBffffffIIfBBHH",
            "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz",
            units="s#EEEooo--O--zz",
            mults="F-000000-----00",
        )
        w.add_messages(
            "IMU",
            TimeUS=_us(s["t"]),
            I=0,
            **{f"Gyr{a.upper()}": s[f"gyro_{a}"] for a in "xyz"},
            **{f"Acc{a.upper()}": s[f"accel_{a}"] for a in "xyz"},
            T=_col(s, "temperature", 35.0),
            GH=1,
            AH=1,
            GHz=hz,
            AHz=hz,
        )
    if "gps" in streams:
        if utc_epoch is None:
            raise ValueError("a gps stream needs utc_epoch for the GPS week and time of week")
        s = streams["gps"]
        utc = utc_epoch + np.asarray(s["t"])
        gps_s = utc + gps_leap_seconds(float(utc[0])) - GPS_EPOCH_UNIX
        w.add_format(
            "GPS",
            "QBBIHBcLLeffffB",
            "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw,U",
            units="s#-s-S-DUmnhnh-",
            mults="F--C--0GGB000--",
        )
        w.add_messages(
            "GPS",
            TimeUS=_us(s["t"]),
            I=0,
            Status=_col(s, "fix", 3),
            GMS=np.round((gps_s % 604800) * 1e3),
            GWk=(gps_s // 604800).astype(np.int64),
            NSats=_col(s, "num_sats", 14),
            HDop=_col(s, "hdop", 0.7),
            Lat=s["lat"],
            Lng=s["lon"],
            Alt=s["alt"],
            Spd=np.hypot(s["vel_n"], s["vel_e"]),
            GCrs=np.degrees(np.arctan2(s["vel_e"], s["vel_n"])) % 360,
            VZ=s["vel_d"],
            U=1,
        )
    if "attitude" in streams:
        s = streams["attitude"]
        r, p, y = (np.degrees(s[k]) for k in ("roll", "pitch", "yaw"))
        w.add_format(
            "ATT",
            "QccccCCCCB",
            "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF",
            units="sddddhhdd-",
            mults="F000000000",
        )
        w.add_messages(
            "ATT",
            TimeUS=_us(s["t"]),
            DesRoll=r,
            Roll=r,
            DesPitch=p,
            Pitch=p,
            DesYaw=y % 360,
            Yaw=y % 360,
            ErrRP=0.01,
            ErrYaw=0.02,
            AEKF=3,
        )
    if "mag" in streams:
        s = streams["mag"]
        w.add_format(
            "MAG",
            "QBhhhhhhhhhBI",
            "TimeUS,I,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOX,MOY,MOZ,Health,S",
            units="s#GGGGGGGGG-s",
            mults="FCCCCCCCCCC-F",
        )
        w.add_messages(
            "MAG",
            TimeUS=_us(s["t"]),
            I=0,
            **{f"Mag{c.upper()}": np.asarray(s[f"mag_{c}"]) * 1000.0 for c in "xyz"},
            Health=1,
            S=_us(s["t"]),
        )
    if "baro" in streams:
        s = streams["baro"]
        w.add_format(
            "BARO",
            "QBfffcIffB",
            "TimeUS,I,Alt,Press,Temp,CRt,SMS,Offset,GndTemp,Health",
            units="s#mPOnsmO-",
            mults="F-00B0C?0-",
        )
        w.add_messages(
            "BARO",
            TimeUS=_us(s["t"]),
            I=0,
            Alt=s["alt"],
            Press=s["pressure"],
            Temp=_col(s, "temperature", 21.0),
            SMS=_us(s["t"]) // 1000,
            Health=1,
        )
    if "motors" in streams:
        s = streams["motors"]
        w.add_format(
            "RCOU",
            "QHHHHHHHHHHHHHH",
            "TimeUS," + ",".join(f"C{i}" for i in range(1, 15)),
            units="sYYYYYYYYYYYYYY",
            mults="F00000000000000",
        )
        chans = {f"C{i}": s[f"pwm_{i}"] for i in range(1, 15) if f"pwm_{i}" in s}
        w.add_messages("RCOU", TimeUS=_us(s["t"]), **chans)
    if "battery" in streams:
        s = streams["battery"]
        dt = np.diff(s["t"], prepend=s["t"][0])
        w.add_format(
            "BAT",
            "QBfffffcfBB",
            "TimeUS,Inst,Volt,VoltR,Curr,CurrTot,EnrgTot,Temp,Res,RemPct,H",
            units="s#vvAaXOw%-",
            mults="F-000!/000-",
        )
        w.add_messages(
            "BAT",
            TimeUS=_us(s["t"]),
            Volt=s["voltage"],
            VoltR=s["voltage"] + 0.012 * s["current"],
            Curr=s["current"],
            CurrTot=np.cumsum(s["current"] * dt) / 3.6,  # mAh
            EnrgTot=np.cumsum(s["current"] * s["voltage"] * dt) / 3600.0,  # Wh
            Temp=25.0,
            Res=0.012,
            RemPct=90,
            H=1,
        )
    if "airspeed" in streams:
        s = streams["airspeed"]
        w.add_format(
            "ARSP",
            "QBffcffBBfB",
            "TimeUS,I,Airspeed,DiffPress,Temp,RawPress,Offset,U,H,Hfp,Pri",
        )
        diff = _col(s, "diff_pressure", None)
        if diff is None:
            diff = 0.5 * 1.225 * np.asarray(s["airspeed"]) ** 2
        w.add_messages(
            "ARSP",
            TimeUS=_us(s["t"]),
            Airspeed=s["airspeed"],
            DiffPress=diff,
            Temp=_col(s, "temperature", 21.0),
            RawPress=diff,
            U=1,
            H=1,
            Pri=1,
        )
    if "air_angles" in streams:
        s = streams["air_angles"]
        w.add_format("AOA", "Qff", "TimeUS,AOA,SSA")
        w.add_messages(
            "AOA",
            TimeUS=_us(s["t"]),
            AOA=np.degrees(_col(s, "alpha", np.nan)),
            SSA=np.degrees(_col(s, "beta", np.nan)),
        )
    w.params.update(params or {})
    return w.write(path)
