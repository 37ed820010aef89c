"""Ingest benchmark: windcli's DataFlash reader against a pymavlink ``recv_match`` loop.

Usage::

    python benchmarks/ingest_bin.py [--size-mb 100] [--file F] [--pymavlink-mb N]

Without ``--file`` it builds (once, cached under ``benchmarks/_data/``) a seeded synthetic
ArduCopter 4.x log with the usual message mix and rates: IMU x2 at 400 Hz, ATT and RATE at
100 Hz, GPS + GPA at 10 Hz, BARO 50 Hz, MAG 25 Hz, RCOU 50 Hz, XKF1..XKF5 for two EKF cores at
25 Hz, BAT and VIBE at 10 Hz, about 900 PARM, MSG and VER. ``windcli.io.read`` runs in a
subprocess so that its peak resident memory can be measured (``RUSAGE_CHILDREN``); the
pymavlink loop runs in another subprocess on the same file, or, with ``--pymavlink-mb N``, on
its first N MB, and its throughput is extrapolated to the whole file.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from windcli.sim.writers.dataflash import DataFlashWriter  # noqa: E402

DATA = ROOT / "benchmarks" / "_data"

# ArduCopter 4.x definitions (format, columns, units, multipliers) from LogStructure.h
DEFS = {
    "PARM": ("QNff", "TimeUS,Name,Value,Default", "s---", "F---"),
    "MSG": ("QZ", "TimeUS,Message", "s-", "F-"),
    "VER": (
        "QBHBBBBIZHBBII",
        "TimeUS,BT,BST,Maj,Min,Pat,FWT,GH,FWS,APJ,BU,FV,IMI,ICI",
        "s-------------",
        "F-------------",
    ),
    "IMU": (
        "QBffffffIIfBBHH",
        "TimeUS,I,GyrX,GyrY,GyrZ,AccX,AccY,AccZ,EG,EA,T,GH,AH,GHz,AHz",
        "s#EEEooo--O--zz",
        "F-000000-----00",
    ),
    "ATT": (
        "QccccCCCCB",
        "TimeUS,DesRoll,Roll,DesPitch,Pitch,DesYaw,Yaw,ErrRP,ErrYaw,AEKF",
        "sddddhhdd-",
        "FBBBBBBBB-",
    ),
    "RATE": (
        "Qfffffffffffff",
        "TimeUS,RDes,R,ROut,PDes,P,POut,YDes,Y,YOut,ADes,A,AOut,AOutSlew",
        "skk-kk-kk-oo--",
        "F?????????BB--",
    ),
    "GPS": (
        "QBBIHBcLLeffffB",
        "TimeUS,I,Status,GMS,GWk,NSats,HDop,Lat,Lng,Alt,Spd,GCrs,VZ,Yaw,U",
        "s#-s-S-DUmnhnh-",
        "F--C-0BGGB000--",
    ),
    "GPA": (
        "QBCCCCfBIH",
        "TimeUS,I,VDop,HAcc,VAcc,SAcc,YAcc,VV,SMS,Delta",
        "s#mmmnd-ss",
        "F-BBBB0-CC",
    ),
    "BARO": (
        "QBfffcfIffB",
        "TimeUS,I,Alt,AltAMSL,Press,Temp,CRt,SMS,Offset,GndTemp,Health",
        "s#mmPOnsmO-",
        "F-000B0C?0-",
    ),
    "MAG": (
        "QBhhhhhhhhhBI",
        "TimeUS,I,MagX,MagY,MagZ,OfsX,OfsY,OfsZ,MOX,MOY,MOZ,Health,S",
        "s#GGGGGGGGG-s",
        "F-CCCCCCCCC-F",
    ),
    "RCOU": (
        "QHHHHHHHHHHHHHH",
        "TimeUS,C1,C2,C3,C4,C5,C6,C7,C8,C9,C10,C11,C12,C13,C14",
        "sYYYYYYYYYYYYYY",
        "F--------------",
    ),
    "XKF1": (
        "QBccCfffffffccce",
        "TimeUS,C,Roll,Pitch,Yaw,VN,VE,VD,dPD,PN,PE,PD,GX,GY,GZ,OH",
        "s#ddhnnnnmmmkkkm",
        "F-BBB0000000BBBB",
    ),
    "XKF2": (
        "QBccccchhhhhhfff",
        "TimeUS,C,AX,AY,AZ,VWN,VWE,MN,ME,MD,MX,MY,MZ,IDX,IDY,IS",
        "s#---nnGGGGGGoor",
        "F----BBCCCCCC000",
    ),
    "XKF3": (
        "QBcccccchhhccff",
        "TimeUS,C,IVN,IVE,IVD,IPN,IPE,IPD,IMX,IMY,IMZ,IYAW,IVT,RErr,ErSc",
        "s#nnnmmmGGGd?--",
        "F-BBBBBBCCCBB00",
    ),
    "XKF4": (
        "QBcccccfffHBIHb",
        "TimeUS,C,SV,SP,SH,SM,SVT,errRP,OFN,OFE,FS,TS,SS,GPS,PI",
        "s#------mm-----",
        "F-------??-----",
    ),
    "XKF5": (
        "QBBhhhcccCCfff",
        "TimeUS,C,NI,FIX,FIY,AFI,HAGL,offset,RI,rng,Herr,eAng,eVel,ePos",
        "s#----m???mrnm",
        "F-----BBBBB000",
    ),
    "BAT": (
        "QBfffffcfBBB",
        "TimeUS,Inst,Volt,VoltR,Curr,CurrTot,EnrgTot,Temp,Res,RemPct,H,SH",
        "s#vvAaXOw%-%",
        "F-000C0?0000",
    ),
    "VIBE": ("QBfffI", "TimeUS,IMU,VibeX,VibeY,VibeZ,Clip", "s#ooo-", "F-000-"),
}

#: messages windcli turns into streams (the pymavlink loop asks for the same ones)
STREAM_TYPES = ["IMU", "GPS", "GPA", "ATT", "MAG", "BARO", "RCOU", "BAT", "XKF2", "PARM", "MSG"]

# bytes per second of flight at the rates above (record sizes from the formats)
RATES = {
    "IMU": 800,
    "ATT": 100,
    "RATE": 100,
    "GPS": 10,
    "GPA": 10,
    "BARO": 50,
    "MAG": 25,
    "RCOU": 50,
    "XKF1": 50,
    "XKF2": 50,
    "XKF3": 50,
    "XKF4": 50,
    "XKF5": 50,
    "BAT": 10,
    "VIBE": 10,
}


def _record_bytes(fmt: str) -> int:
    sizes = dict.fromkeys("bBM", 1) | dict.fromkeys("hHcC", 2) | dict.fromkeys("iIfeEL", 4)
    sizes |= dict.fromkeys("qQd", 8) | {"n": 4, "N": 16, "Z": 64, "a": 64}
    return 3 + sum(sizes[c] for c in fmt)


def build_log(path: Path, size_mb: float, seed: int = 1) -> Path:
    """Write a seeded synthetic ArduCopter 4.x flight of about ``size_mb`` MB to ``path``."""
    rng = np.random.default_rng(seed)
    per_s = sum(RATES[k] * _record_bytes(DEFS[k][0]) for k in RATES)
    dur = size_mb * 1e6 / per_s
    w = DataFlashWriter()
    for name, (fmt, cols, units, mults) in DEFS.items():
        w.add_format(name, fmt, cols, units, mults)
    t0 = 5_000_000  # the log starts 5 s after boot

    def times(hz: float, offset_us: int = 0) -> np.ndarray:
        n = int(dur * hz)
        return t0 + offset_us + np.round(np.arange(n) * (1e6 / hz)).astype(np.int64)

    # a 60 m circle at 6 m/s, 30 m up, in a 4 m/s wind from the west
    def state(t_us):
        t = (t_us - t0) * 1e-6
        om = 6.0 / 60.0
        yaw = np.mod(om * t + np.pi / 2, 2 * np.pi)
        roll = np.arctan(6.0 * om / 9.81) + 0.02 * np.sin(3.1 * t)
        pitch = -0.08 + 0.02 * np.sin(1.7 * t)
        n, e = 60.0 * np.cos(om * t), 60.0 * np.sin(om * t)
        vn, ve = -6.0 * np.sin(om * t), 6.0 * np.cos(om * t)
        return t, roll, pitch, yaw, n, e, vn, ve

    lat0, lon0, alt0 = -35.3632621, 149.1652374, 584.0
    w.add_messages("MSG", TimeUS=t0, Message="ArduCopter V4.5.7 (2a3dc4b7)")
    w.add_messages("MSG", TimeUS=t0, Message="Frame: QUAD/X")
    w.add_messages("VER", TimeUS=t0, BT=50, Maj=4, Min=5, Pat=7, FWT=255, FWS="ArduCopter V4.5.7")
    params = {f"P{i:04d}_BENCH": float(i) for i in range(880)}
    params |= {
        "MOT_PWM_MIN": 1000.0,
        "MOT_PWM_MAX": 2000.0,
        "MOT_SPIN_MIN": 0.15,
        "FRAME_CLASS": 1.0,
        "AHRS_EKF_TYPE": 3.0,
    }
    params |= {f"SERVO{i}_FUNCTION": float(32 + i) for i in range(1, 5)}
    w.add_messages("PARM", TimeUS=t0, Name=list(params), Value=list(params.values()), Default=0.0)
    for inst in (0, 1):
        tt = times(400, 37 * inst)
        _, roll, pitch, yaw, *_ = state(tt)
        n = len(tt)
        w.add_messages(
            "IMU",
            TimeUS=tt,
            I=inst,
            GyrX=0.02 * np.cos(3.1 * tt * 1e-6) + rng.normal(0, 0.01, n),
            GyrY=rng.normal(0, 0.01, n),
            GyrZ=0.1 + rng.normal(0, 0.01, n),
            AccX=9.81 * np.sin(pitch) + rng.normal(0, 0.3, n),
            AccY=-9.81 * np.sin(roll) + rng.normal(0, 0.3, n),
            AccZ=-9.81 * np.cos(roll) * np.cos(pitch) + rng.normal(0, 0.5, n),
            T=45.0 + inst,
            GH=1,
            AH=1,
            GHz=400,
            AHz=400,
        )
    tt = times(100, 11)
    _, roll, pitch, yaw, *_ = state(tt)
    w.add_messages(
        "ATT",
        TimeUS=tt,
        DesRoll=np.degrees(roll),
        Roll=np.degrees(roll) + rng.normal(0, 0.2, len(tt)),
        DesPitch=np.degrees(pitch),
        Pitch=np.degrees(pitch) + rng.normal(0, 0.2, len(tt)),
        DesYaw=np.degrees(yaw),
        Yaw=np.degrees(yaw),
        AEKF=3,
    )
    tt = times(100, 13)
    w.add_messages("RATE", TimeUS=tt, R=rng.normal(0, 1, len(tt)), A=rng.normal(0, 0.1, len(tt)))
    tt = times(10, 101)
    t, *_, n_, e_, vn, ve = state(tt)
    lat = lat0 + np.degrees(n_ / 6378137.0)
    lon = lon0 + np.degrees(e_ / (6378137.0 * np.cos(np.radians(lat0))))
    gms = 200_000_000 + (t * 1000).astype(np.int64)
    w.add_messages(
        "GPS",
        TimeUS=tt,
        I=0,
        Status=3,
        GMS=gms,
        GWk=2330,
        NSats=16,
        HDop=0.7,
        Lat=lat,
        Lng=lon,
        Alt=alt0 + 30.0,
        Spd=np.hypot(vn, ve),
        GCrs=np.mod(np.degrees(np.arctan2(ve, vn)), 360),
        VZ=rng.normal(0, 0.1, len(tt)),
        U=1,
    )
    w.add_messages("GPA", TimeUS=tt, I=0, VDop=1.1, HAcc=0.6, VAcc=0.9, SAcc=0.2, VV=1)
    tt = times(50, 53)
    w.add_messages(
        "BARO",
        TimeUS=tt,
        I=0,
        Alt=30 + rng.normal(0, 0.2, len(tt)),
        AltAMSL=614.0,
        Press=94800 + rng.normal(0, 3, len(tt)),
        Temp=31.5,
        Health=1,
    )
    tt = times(25, 71)
    w.add_messages(
        "MAG",
        TimeUS=tt,
        I=0,
        MagX=rng.normal(220, 5, len(tt)),
        MagY=rng.normal(180, 5, len(tt)),
        MagZ=rng.normal(-510, 5, len(tt)),
        Health=1,
    )
    tt = times(50, 83)
    pwm = {f"C{i}": 1500 + rng.normal(0, 40, len(tt)) for i in range(1, 5)}
    w.add_messages("RCOU", TimeUS=tt, **pwm)
    for core in (0, 1):
        tt = times(25, 151 + core)
        _, roll, pitch, yaw, n_, e_, vn, ve = state(tt)
        k = len(tt)
        w.add_messages(
            "XKF1",
            TimeUS=tt,
            C=core,
            Roll=np.degrees(roll),
            Pitch=np.degrees(pitch),
            Yaw=np.degrees(yaw),
            VN=vn,
            VE=ve,
            PN=n_,
            PE=e_,
            PD=-30.0,
        )
        w.add_messages(
            "XKF2",
            TimeUS=tt,
            C=core,
            VWN=rng.normal(0, 0.1, k),
            VWE=4.0 + rng.normal(0, 0.1, k),
            MN=220,
            ME=180,
            MD=-510,
        )
        w.add_messages("XKF3", TimeUS=tt, C=core, IVN=rng.normal(0, 0.1, k))
        w.add_messages("XKF4", TimeUS=tt, C=core, SV=0.1, SP=0.1, SH=0.1, TS=16)
        w.add_messages("XKF5", TimeUS=tt, C=core, HAGL=30.0, eAng=0.001)
    tt = times(10, 191)
    t = (tt - t0) * 1e-6
    w.add_messages(
        "BAT",
        TimeUS=tt,
        Inst=0,
        Volt=16.4 - 2.0 * t / dur,
        VoltR=16.6 - 2.0 * t / dur,
        Curr=18.0 + rng.normal(0, 1, len(tt)),
        CurrTot=18.0 * t / 3.6,
        Temp=25.0,
    )
    w.add_messages("VIBE", TimeUS=tt, IMU=0, VibeX=3.0, VibeY=3.0, VibeZ=5.0)
    path.parent.mkdir(parents=True, exist_ok=True)
    return w.write(path)


_WINDCLI_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
from windcli import io
t1 = time.perf_counter()
f = io.read(sys.argv[1], format="dataflash")
t2 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "read_s": t2 - t1,
                  "rows": {k: len(s) for k, s in f.streams.items()},
                  "warnings": f.meta.warnings}))
"""

_INGEST_CHILD = r"""
import json, sys, tempfile, time
from windcli.ingest import ingest
with tempfile.TemporaryDirectory() as out:
    t0 = time.perf_counter()
    ingest(sys.argv[1], out, format="dataflash")
    print(json.dumps({"ingest_s": time.perf_counter() - t0}))
"""

_PYMAVLINK_CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
from pymavlink import mavutil
types = json.loads(sys.argv[2]) if sys.argv[2] != "all" else None
t1 = time.perf_counter()
m = mavutil.mavlink_connection(sys.argv[1])
n = 0
while True:
    msg = m.recv_match(type=types, blocking=False)
    if msg is None:
        break
    n += 1
t2 = time.perf_counter()
print(json.dumps({"read_s": t2 - t1, "messages": n}))
"""


def _child(code: str, *args: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    r = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, check=False
    )
    if r.returncode != 0:
        raise SystemExit(f"child failed:\n{r.stderr[-3000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size-mb", type=float, default=100.0, help="synthetic log size (MB)")
    ap.add_argument("--file", type=Path, help="time this log instead of a synthetic one")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument(
        "--pymavlink-mb",
        type=float,
        default=None,
        help="time pymavlink on the first N MB only and extrapolate its throughput",
    )
    ap.add_argument("--pymavlink-all", action="store_true", help="pymavlink reads every type")
    ap.add_argument("--no-pymavlink", action="store_true")
    args = ap.parse_args(argv)

    if args.file:
        path = args.file
    else:
        path = DATA / f"copter4x_{args.size_mb:g}MB_seed{args.seed}.bin"
        if not path.exists():
            t = time.perf_counter()
            build_log(path, args.size_mb, args.seed)
            print(f"built {path} in {time.perf_counter() - t:.1f} s (cached for next time)")
    size = path.stat().st_size
    mb = size / 1e6
    print(f"file: {path}  {mb:.1f} MB")

    w = _child(_WINDCLI_CHILD, str(path))
    rss_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    wsec = w["read_s"]
    rows = sum(w["rows"].values())
    print(
        f"windcli: {wsec:.2f} s  ({mb / wsec:.1f} MB/s), {rows} rows in {len(w['rows'])} "
        f"streams, peak RSS {rss_mb:.0f} MB  (+{w['import_s']:.2f} s import)"
    )
    if w["warnings"]:
        print("  warnings:", w["warnings"])
    g = _child(_INGEST_CHILD, str(path))
    rss_mb = max(rss_mb, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0)
    print(
        f"windcli ingest (read + Parquet flight folder, first log of a fresh process): "
        f"{g['ingest_s']:.2f} s ({mb / g['ingest_s']:.0f} MB/s), "
        f"peak RSS of either run {rss_mb:.0f} MB"
    )
    if args.no_pymavlink:
        return 0
    types = "all" if args.pymavlink_all else json.dumps(STREAM_TYPES)
    what = "every message" if args.pymavlink_all else f"recv_match(type={STREAM_TYPES})"
    if args.pymavlink_mb and args.pymavlink_mb * 1e6 < size:
        head = DATA / f"{path.stem}_head{args.pymavlink_mb:g}MB.bin"
        DATA.mkdir(parents=True, exist_ok=True)
        with open(path, "rb") as src, open(head, "wb") as dst:
            dst.write(src.read(int(args.pymavlink_mb * 1e6)))
        p = _child(_PYMAVLINK_CHILD, str(head), types)
        psec = p["read_s"] * size / head.stat().st_size
        print(
            f"pymavlink: {p['read_s']:.1f} s for the first {args.pymavlink_mb:g} MB "
            f"({p['messages']} messages, {what}) -> EXTRAPOLATED {psec:.1f} s for {mb:.1f} MB"
        )
    else:
        p = _child(_PYMAVLINK_CHILD, str(path), types)
        psec = p["read_s"]
        print(f"pymavlink: {psec:.1f} s measured ({p['messages']} messages, {what})")
    print(f"ratio: windcli is {psec / wsec:.1f}x faster than pymavlink")
    if mb < 50:
        print("targets: not judged (they are for logs of 100 MB; fixed costs dominate here)")
        return 0
    print(
        f"targets: >= 20x: {'ok' if psec / wsec >= 20 else 'MISSED'}; "
        f"ingest >= 100 MB/s: {'ok' if mb / g['ingest_s'] >= 100 else 'MISSED'}; "
        f"< 2 GB peak: {'ok' if rss_mb < 2048 else 'MISSED'}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
