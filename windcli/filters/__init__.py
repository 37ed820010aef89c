"""Wind estimators (DESIGN.md, section Filters) and the shared runner.

:data:`FILTERS` maps a filter name to its module; every module follows the contract of
:mod:`windcli.filters.runner` (NAME, DESCRIPTION, NEEDS, MEASUREMENTS, Config, prepare,
kernel, or estimate for loop-free filters). Run one with :func:`windcli.filters.runner.run`.
"""

FILTERS: dict[str, str] = {
    "iekf": "windcli.filters.iekf",
    "ekf": "windcli.filters.ekf",
    "tekf": "windcli.filters.tekf",
    "static": "windcli.filters.static",
    "mekf": "windcli.filters.mekf",
    "v-ukf": "windcli.filters.v_ukf",
    "va-ukf": "windcli.filters.va_ukf",
    "fw-iekf": "windcli.filters.fw_iekf",
    "fw-ekf": "windcli.filters.fw_ekf",
    "fw-ekf-euler": "windcli.filters.fw_ekf_euler",
    "triangle": "windcli.filters.triangle",
}

__all__ = ["FILTERS"]
