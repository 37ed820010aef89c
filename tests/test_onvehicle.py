"""An anemometer on the vehicle -> NED wind truth (windcli.compare.onvehicle): a hand-worked
case with mounting and lever arm, and a round trip on the sample hover's own attitude, GPS
velocity and gyro against its simulator truth, through a CSV flight record and compare."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import ROOT
from windcli.compare.align import interpolate
from windcli.compare.core import read_truth
from windcli.compare.onvehicle import mounting_matrix, vehicle_anemometer_truth
from windcli.errors import WindcliError
from windcli.flight import Flight, Stream
from windcli.geometry import euler_to_rotmat
from windcli.io import read

SAMPLES = ROOT / "sample_logs"


def _flight(t, yaw, v, gyro, anem):
    n = len(t)
    f = Flight()
    z = np.zeros(n)
    att = {"t": t, "roll": z, "pitch": z, "yaw": np.full(n, yaw)}
    f.add(Stream("attitude", att))
    vel = {f"vel_{c}": np.full(n, v[i]) for i, c in enumerate("ned")}
    f.add(Stream("gps", {"t": t, "lat": z + 52, "lon": z + 4, "alt": z + 10, **vel}))
    f.add(Stream("imu", {"t": t, **{f"gyro_{c}": np.full(n, gyro[i]) for i, c in enumerate("xyz")},
                         **{f"accel_{c}": z for c in "xyz"}}))  # fmt: skip
    f.add(Stream("anemometer", {"t": t, **{f"anem_{c}": np.full(n, anem[i])
                                           for i, c in enumerate("xyz")}}))  # fmt: skip
    return f


def test_hand_worked_mounting_and_lever_arm():
    """Level, facing east (body y points south), flying north at 2 m/s, yawing at 0.5 rad/s;
    wind 5 m/s blowing north. Air relative to the body: R^T (w - v) = (0, -3, 0) (3 m/s from
    the south, i.e. toward the body's -y); the sensor 0.5 m ahead of the IMU moves at
    omega x r = (0, 0.25, 0), so it sees (0, -3.25, 0); mounted with yaw 90 deg (its x axis
    along the body's y) it reads (-3.25, 0, 0)."""
    t = np.arange(0.0, 2.0, 0.1)
    f = _flight(t, math.pi / 2, (2.0, 0.0, 0.0), (0.0, 0.0, 0.5), (-3.25, 0.0, 0.0))
    w = vehicle_anemometer_truth(f, mount_deg=(0, 0, 90), lever_arm=(0.5, 0, 0))["wind_truth"]
    np.testing.assert_allclose(w["wind_n"], 5.0, atol=1e-12)
    np.testing.assert_allclose(w["wind_e"], 0.0, atol=1e-12)
    np.testing.assert_allclose(w["direction_from"], math.pi, atol=1e-12)  # from the south
    # without the lever arm the yaw rate is read as 0.25 m/s more wind
    w0 = vehicle_anemometer_truth(f, mount_deg=(0, 0, 90))["wind_truth"]
    np.testing.assert_allclose(w0["wind_n"], 5.25, atol=1e-12)
    np.testing.assert_allclose(mounting_matrix((0, 0, 90)) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    del f.streams["imu"]
    with pytest.raises(WindcliError, match="lever arm needs the gyro"):
        vehicle_anemometer_truth(f, lever_arm=(0.5, 0, 0))


def test_round_trip_on_the_sample_hover_through_a_csv_and_compare(tmp_path):
    from click.testing import CliRunner

    from windcli.cli import main
    from windcli.estimate import estimate

    fl = read(SAMPLES / "quad_hover.bin")
    truth = read_truth(SAMPLES / "quad_hover_truth.parquet")["wind_truth"]
    att, gps, imu = fl["attitude"], fl["gps"], fl["imu"]
    t = np.asarray(att.t, float)
    t = t[(t > gps.t[0] + 1) & (t < min(gps.t[-1], truth.t[-1]) - 1)]
    ang = [
        interpolate(att.t, np.unwrap(np.asarray(att[c], float)), t)
        for c in ("roll", "pitch", "yaw")
    ]
    R = euler_to_rotmat(*ang)
    v = np.stack([interpolate(gps.t, gps[f"vel_{c}"], t) for c in "ned"], -1)
    om = np.stack([interpolate(imu.t, imu[f"gyro_{c}"], t) for c in "xyz"], -1)
    w = np.stack([interpolate(truth.t, truth[f"wind_{c}"], t) for c in "ned"], -1)
    r, mount = np.array([0.1, 0.0, -0.4]), (0.0, 0.0, 45.0)
    u = np.einsum("nji,nj->ni", R, w - v) - np.cross(om, r)  # R^T (w - v) - omega x r
    u_sensor = u @ mounting_matrix(mount)  # M^T u
    f2 = Flight(meta=fl.meta)
    for s in ("attitude", "gps", "imu"):
        f2.add(fl[s])
    f2.add(Stream("anemometer", {"t": t, **{f"anem_{c}": u_sensor[:, i]
                                            for i, c in enumerate("xyz")}}))  # fmt: skip
    got = read_truth(f2, mount_deg=mount, lever_arm=r)["wind_truth"]
    for i, c in enumerate("ned"):
        np.testing.assert_allclose(got[f"wind_{c}"], w[:, i], atol=1e-9, err_msg=c)
    assert got.attrs["on_vehicle"] and got.attrs["lever_arm"] == [0.1, 0.0, -0.4]
    # through a CSV flight record (mounting 0, no lever arm): compare takes it as the truth
    u0 = np.einsum("nji,nj->ni", R, w - v)
    utc = fl.meta.utc_epoch
    lines = ["t,lat,lon,alt,vn,ve,vd,roll,pitch,yaw,ax,ay,az"]
    g = {c: interpolate(gps.t, gps[c], t) for c in ("lat", "lon", "alt")}
    for k in range(len(t)):
        vals = (g["lat"][k], g["lon"][k], g["alt"][k], *v[k], *ang_k(ang, k), *u0[k])
        lines.append(f"{utc + t[k]:.3f}," + ",".join(f"{x:.10g}" for x in vals))
    p = tmp_path / "vehicle_with_sonic.csv"
    p.write_text("\n".join(lines) + "\n")
    m = tmp_path / "map.toml"
    m.write_text(
        'time = "t"\ntime_format = "epoch"\n[columns]\nlat = "lat"\nlon = "lon"\nalt = "alt"\n'
        'vel_x = "vn"\nvel_y = "ve"\nvel_z = "vd"\nroll = {column = "roll", unit = "rad"}\n'
        'pitch = {column = "pitch", unit = "rad"}\nyaw = {column = "yaw", unit = "rad"}\n'
        'anem_x = "ax"\nanem_y = "ay"\nanem_z = "az"\n'
    )
    ingested = tmp_path / "truthflight"
    r_ = CliRunner().invoke(main, ["ingest", str(p), "--format", "flight-csv", "--columns",
                                   str(m), "-o", str(ingested)])  # fmt: skip
    assert r_.exit_code == 0, r_.output
    est = tmp_path / "est"
    estimate(SAMPLES / "quad_hover.bin", ROOT / "calibration" / "sk8_paper.toml", ["tekf"],
             out=est)  # fmt: skip
    folder = next(ingested.iterdir())
    r_ = CliRunner().invoke(main, ["compare", str(est), "--truth", str(folder), "--json"])
    assert r_.exit_code == 0, r_.output
    import json

    e = json.loads(r_.stdout)["estimators"][0]
    sim_truth = str(SAMPLES / "quad_hover_truth.parquet")
    ref = CliRunner().invoke(main, ["compare", str(est), "--truth", sim_truth, "--json"])
    e0 = json.loads(ref.stdout)["estimators"][0]
    # the same wind as the simulator's truth, but at 10 Hz instead of its 200 Hz rows (2 %
    # less turbulence reaches the estimate's rows); a wrong rotation would be metres off
    assert abs(e["samples"] - e0["samples"]) <= 1  # one at the window's edge (stamps to 1 ms)
    assert e["speed_rmse"] == pytest.approx(e0["speed_rmse"], rel=0.05), (e, e0)
    assert e["speed_rmse"] > 0.3  # not a copy of the estimate


def ang_k(ang, k):
    return (ang[0][k], ang[1][k], ang[2][k])
