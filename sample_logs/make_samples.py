"""Regenerate the bundled sample logs (seeded, deterministic).

    python sample_logs/make_samples.py [OUT_DIR]     # default: writes sample_logs/quad_hover.*

An interim generator until ``windcli simulate`` (the simulator issue) replaces it: a
kinematically consistent quadcopter hover in a gusty wind, written as an ArduCopter 4.x
DataFlash log, and a TriSonica Mini serial capture from a mast beside the hover point.

What is consistent: the attitude tilts the thrust so that thrust, weight and a quadratic drag
-c |v_r| v_r (v_r = v - w, c = 0.35 kg/m) balance the acceleration of the commanded path; the
accelerometer reads R^T (a - g) and the gyro the body rates of that attitude (plus noise and
constant biases); GPS, barometer and magnetometer see the same path. What is not: no rotor
dynamics or controller, and the motor PWM comes from a simple thrust ~ p^2 V map.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np

from windcli.geometry import gps_leap_seconds, ned_to_geodetic
from windcli.sim.writers.dataflash import DataFlashWriter

HERE = Path(__file__).resolve().parent
G = 9.80665
MASS = 7.91  # kg, the SK8 of paper 001
DRAG_C = 0.35  # kg/m, isotropic quadratic drag
HOME = (52.0017, 4.3736, 1.5)  # lat, lon (deg), alt (m): a field near Delft
START_UTC = dt.datetime(2026, 6, 15, 10, 0, 0, tzinfo=dt.UTC)  # boot time
GPS_EPOCH = dt.datetime(1980, 1, 6, tzinfo=dt.UTC)
TRISONICA_CLOCK_OFFSET = 0.8  # s: the logger PC's clock runs ahead of GPS-derived UTC


def smooth_noise(rng, n, dt_s, tau, sigma, smooth=0.7, order=3):
    """Gauss-Markov noise (time constant tau, std about sigma), low-passed ``order`` times more.

    Each extra first-order filter (time constant ``smooth``) buys one derivative: the path is
    differentiated twice for the acceleration and the attitude once more for the gyro.
    """
    from scipy.signal import lfilter

    a = np.exp(-dt_s / tau)
    x = lfilter([np.sqrt(1 - a * a)], [1, -a], rng.normal(0.0, sigma, n + int(5 * tau / dt_s)))
    b = np.exp(-dt_s / smooth)
    for _ in range(order):
        x = lfilter([1 - b], [1, -b], x)
    return x[-n:]


def smoothstep(x):
    """0 -> 1 with continuous first and second derivatives (the acceleration must not jump)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * x * (x * (6 * x - 15) + 10)


def rotation_matrices(roll, pitch, yaw):
    cr, sr, cp, sp, cy, sy = (
        np.cos(roll),
        np.sin(roll),
        np.cos(pitch),
        np.sin(pitch),
        np.cos(yaw),
        np.sin(yaw),
    )
    return np.stack(
        [
            np.stack([cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy], -1),
            np.stack([cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy], -1),
            np.stack([-sp, sr * cp, cr * cp], -1),
        ],
        -2,
    )


def simulate(seed=7, duration=120.0, imu_hz=200.0, wind_speed=6.0, wind_from_deg=250.0):
    rng = np.random.default_rng(seed)
    dt_s = 1.0 / imu_hz
    t = np.arange(0.0, duration, dt_s)
    n = len(t)
    # path: on the ground 5 s, climb to 20 m over 6 s, hover with a slow wander, land at the end
    up = smoothstep((t - 5.0) / 6.0) * (1 - smoothstep((t - (duration - 9.0)) / 6.0))
    flying = up > 0
    wander = np.stack([smooth_noise(rng, n, dt_s, 8.0, 0.4, smooth=2.0) for _ in range(2)])
    pos = np.stack([wander[0] * up, wander[1] * up, -20.0 * up])
    vel = np.gradient(pos, dt_s, axis=1)
    acc = np.gradient(vel, dt_s, axis=1)
    # wind: mean from wind_from_deg plus gusts (blowing-to NED)
    d = np.radians(wind_from_deg)
    gust = np.stack([smooth_noise(rng, n, dt_s, 3.0, s) for s in (0.8, 0.8, 0.2)])
    wind = np.array([-wind_speed * np.cos(d), -wind_speed * np.sin(d), 0.0])[:, None] + gust
    # attitude: thrust along -b3 balances m a = m g e3 + f_drag - T b3
    v_r = vel - wind
    f_drag = -DRAG_C * np.linalg.norm(v_r, axis=0) * v_r
    need = MASS * G * np.array([0, 0, 1.0])[:, None] + f_drag - MASS * acc
    thrust = np.linalg.norm(need, axis=0)
    b3 = need / thrust
    yaw = np.radians(30.0) + 0.05 * np.sin(2 * np.pi * t / 40.0)
    bx = np.cos(yaw) * b3[0] + np.sin(yaw) * b3[1]
    by = -np.sin(yaw) * b3[0] + np.cos(yaw) * b3[1]
    # on the ground the vehicle sits level; blend smoothly so the gyro sees no step at lift-off
    airborne = smoothstep(up / 0.05)
    roll = airborne * -np.arcsin(np.clip(by, -1, 1))
    pitch = airborne * np.arctan2(bx, b3[2])
    thrust = airborne * thrust
    R = rotation_matrices(roll, pitch, yaw)
    # gyro: body rates from the attitude sequence, omega^ = R^T dR/dt (skew part)
    dR = np.gradient(R, dt_s, axis=0)
    W = np.einsum("nji,njk->nik", R, dR)
    gyro = np.stack([W[:, 2, 1] - W[:, 1, 2], W[:, 0, 2] - W[:, 2, 0], W[:, 1, 0] - W[:, 0, 1]]) / 2
    sf_ned = acc - G * np.array([0, 0, 1.0])[:, None]
    accel = np.einsum("nji,jn->in", R, sf_ned)
    gyro += rng.normal(0, 0.004, (3, n)) + rng.normal(0, 0.002, (3, 1))
    accel += rng.normal(0, 0.06, (3, n)) + rng.normal(0, 0.03, (3, 1))
    mag_ned = np.array([0.183, 0.005, 0.445])  # gauss, the Earth's field near Delft
    mag = np.einsum("nji,j->in", R, mag_ned) + rng.normal(0, 0.004, (3, n))
    volt = 25.2 - 1.6 * t / duration + np.where(flying, -0.4, 0.0) + rng.normal(0, 0.02, n)
    # per-motor thrust T/4 = k p^2 (V / 24): p in 0..1 -> PWM 1000..2000
    k = 40.0
    p = np.sqrt(np.clip(thrust / 4 / (k * volt / 24.0), 0, 1))
    pwm = np.where(flying, 1000 + 1000 * p, 1000.0)
    return dict(
        t=t,
        pos=pos,
        vel=vel,
        wind=wind,
        roll=roll,
        pitch=pitch,
        yaw=yaw,
        gyro=gyro,
        accel=accel,
        mag=mag,
        volt=volt,
        pwm=pwm,
        thrust=thrust,
        rng=rng,
    )


def write_bin(sim, path):
    t, rng = sim["t"], sim["rng"]
    us = np.round(t * 1e6).astype(np.int64) + 2_000_000  # logging starts 2 s after boot
    w = DataFlashWriter()
    w.add_format("MSG", "QZ", "TimeUS,Message")
    w.add_messages("MSG", TimeUS=[us[0]], Message=["ArduCopter V4.5.7 (windcli sample)"])
    w.add_format(
        "IMU",
        "QBffffffIIfBBHH",
        "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz",
        units="s#EEEooo--O--zz",
        mults="F-000000-----00",
    )
    g, a = sim["gyro"], sim["accel"]
    n = len(t)
    w.add_messages(
        "IMU",
        TimeUS=us,
        I=0,
        GyrX=g[0],
        GyrY=g[1],
        GyrZ=g[2],
        AccX=a[0],
        AccY=a[1],
        AccZ=a[2],
        EG=0,
        EA=0,
        T=35.0,
        GH=1,
        AH=1,
        GHz=200,
        AHz=200,
    )
    # GPS at 5 Hz
    gi = np.arange(0, n, 40)
    lat, lon, alt = ned_to_geodetic(*sim["pos"][:, gi], *HOME)
    pn = rng.normal(0, 1e-6, (2, len(gi)))  # ~0.1 m horizontal noise
    v = sim["vel"][:, gi] + rng.normal(0, 0.08, (3, len(gi)))
    utc = START_UTC.timestamp() + us[gi] * 1e-6
    gps_s = utc + gps_leap_seconds(utc[0]) - GPS_EPOCH.timestamp()
    w.add_format(
        "GPS",
        "QBBIHBcLLeffffB",
        "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw,U",
        units="s#-s-S-DUmnhnh-",
        mults="F--C--0GGB000--",
    )
    w.add_messages(
        "GPS",
        TimeUS=us[gi],
        I=0,
        Status=3,
        GMS=np.round((gps_s % 604800) * 1e3),
        GWk=(gps_s // 604800).astype(int),
        NSats=14,
        HDop=0.7,
        Lat=lat + pn[0],
        Lng=lon + pn[1],
        Alt=alt + rng.normal(0, 0.3, len(gi)),
        Spd=np.hypot(v[0], v[1]),
        GCrs=np.degrees(np.arctan2(v[1], v[0])) % 360,
        VZ=v[2],
        Yaw=0.0,
        U=1,
    )
    # 10 Hz streams
    si = np.arange(0, n, 20)
    w.add_format(
        "ATT",
        "QccccCCCCB",
        "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF",
        units="sddddhhdd-",
        mults="F000000000",
    )
    r, pi_, y = (np.degrees(sim[k][si]) for k in ("roll", "pitch", "yaw"))
    w.add_messages(
        "ATT",
        TimeUS=us[si],
        DesRoll=r,
        Roll=r,
        DesPitch=pi_,
        Pitch=pi_,
        DesYaw=y % 360,
        Yaw=y % 360,
        ErrRP=0.01,
        ErrYaw=0.02,
        AEKF=3,
    )
    m = sim["mag"][:, si] * 1000.0  # mGauss
    w.add_format(
        "MAG",
        "QBhhhhhhhhhBI",
        "TimeUS,I,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOX,MOY,MOZ,Health,S",
        units="s#GGGGGGGGG-s",
        mults="FCCCCCCCCCC-F",
    )
    w.add_messages(
        "MAG",
        TimeUS=us[si],
        I=0,
        MagX=m[0],
        MagY=m[1],
        MagZ=m[2],
        OfsX=0,
        OfsY=0,
        OfsZ=0,
        MOX=0,
        MOY=0,
        MOZ=0,
        Health=1,
        S=us[si],
    )
    balt = -sim["pos"][2, si] + rng.normal(0, 0.1, len(si))
    w.add_format(
        "BARO",
        "QBfffcIffB",
        "TimeUS,I,Alt,Press,Temp,CRt,SMS,Offset,GndTemp,Health",
        units="s#mPOnsmO-",
        mults="F-00B0C?0-",
    )
    w.add_messages(
        "BARO",
        TimeUS=us[si],
        I=0,
        Alt=balt,
        Press=101325.0 - 12.0 * balt,
        Temp=21.0,
        CRt=0.0,
        SMS=(us[si] // 1000),
        Offset=0.0,
        GndTemp=21.0,
        Health=1,
    )
    pwm = np.round(sim["pwm"][si]).astype(int)
    w.add_format(
        "RCOU",
        "QHHHHHHHHHHHHHH",
        "TimeUS," + ",".join(f"C{i}" for i in range(1, 15)),
        units="sYYYYYYYYYYYYYY",
        mults="F00000000000000",
    )
    chans = {f"C{i}": (pwm + rng.integers(-6, 7, len(si)) if i <= 4 else 0) for i in range(1, 15)}
    w.add_messages("RCOU", TimeUS=us[si], **chans)
    curr = 2.0 + 0.16 * sim["thrust"][si]
    w.add_format(
        "BAT",
        "QBfffffcfBB",
        "TimeUS,Inst,Volt,VoltR,Curr,CurrTot,EnrgTot,Temp,Res,RemPct,H",
        units="s#vvAaXOw%-",
        mults="F-000!/000-",
    )
    w.add_messages(
        "BAT",
        TimeUS=us[si],
        Inst=0,
        Volt=sim["volt"][si],
        VoltR=sim["volt"][si],
        Curr=curr,
        CurrTot=np.cumsum(curr) * 0.1 / 3.6,
        EnrgTot=0.0,
        Temp=0.0,
        Res=0.012,
        RemPct=90,
        H=1,
    )
    w.params.update(
        {
            "MOT_PWM_MIN": 1000,
            "MOT_PWM_MAX": 2000,
            "MOT_SPIN_MIN": 0.15,
            "FRAME_CLASS": 1,
            "SERVO1_FUNCTION": 33,
            "SERVO2_FUNCTION": 34,
            "SERVO3_FUNCTION": 35,
            "SERVO4_FUNCTION": 36,
            "INS_GYRO_FILTER": 20,
        }
    )
    w.write(path)


def trisonica_field(tag, v, width=2, decimals=2):
    sign = "-" if v < 0 else " "
    return f"{tag} {sign}{abs(v):0{width + decimals + 1}.{decimals}f}"


def write_trisonica(sim, path, rate=5.0):
    """Mast anemometer at the hover point, N mark to true north, orientuv otsm."""
    t, rng = sim["t"], sim["rng"]
    step = int(round(1.0 / rate / (t[1] - t[0])))
    idx = np.arange(0, len(t), step)
    wn, we, wd = sim["wind"][:, idx] + rng.normal(0, 0.05, (3, len(idx)))
    u, v, wup = -wn, -we, -wd  # otsm: +U from north, +V from east
    lines = []
    for i, k in enumerate(idx):
        stamp = START_UTC + dt.timedelta(seconds=t[k] + 2.0 + TRISONICA_CLOCK_OFFSET)
        s3 = np.sqrt(u[i] ** 2 + v[i] ** 2 + wup[i] ** 2)
        s2 = np.hypot(u[i], v[i])
        d = np.degrees(np.arctan2(-we[i], -wn[i])) % 360
        dv = np.degrees(np.arctan2(wup[i], s2))
        fields = [
            trisonica_field("S", s3),
            trisonica_field("S2", s2),
            f"D  {d:03.0f}",
            f"DV {'-' if dv < 0 else ' '}{abs(dv):03.0f}",
            trisonica_field("U", u[i]),
            trisonica_field("V", v[i]),
            trisonica_field("W", wup[i]),
            trisonica_field("T", 21.0 + 0.3 * np.sin(t[k] / 30)),
            trisonica_field("H", 55.0),
            f"P  {1012.4:07.2f}",
        ]
        if i in (123, 124, 400):  # the instrument's own error values, as real captures have
            fields[4] = "U -99.50"
            fields[6] = "W -99.50"
        lines.append(
            stamp.isoformat(timespec="milliseconds").replace("+00:00", "Z") + " " + " ".join(fields)
        )
    Path(path).write_text("\n".join(lines) + "\n")


def main(out: Path = HERE) -> list[Path]:
    """Write the samples into ``out``; returns the paths written."""
    out = Path(out)
    sim = simulate()
    paths = [out / "quad_hover.bin", out / "quad_hover_trisonica.txt"]
    write_bin(sim, paths[0])
    write_trisonica(sim, paths[1])
    return paths


if __name__ == "__main__":
    import sys

    for p in main(Path(sys.argv[1]) if len(sys.argv) > 1 else HERE):
        print("wrote", p)
