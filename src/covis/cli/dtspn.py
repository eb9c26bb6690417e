"""`covis dtspn INSTANCE.txt --rho R`: a short closed Dubins tour through disk regions."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from covis.cli._app import app
from covis.cli._common import print_json, user_errors


@app.command("dtspn")
@user_errors
def dtspn_command(
    instance: Annotated[Path, typer.Argument(help="Disk regions, one 'x y radius' per line.")],
    rho: Annotated[float, typer.Option("--rho", help="Turning radius (m), > 0.")],
    time_limit: Annotated[float, typer.Option("--time-limit", help="Search time (s).")] = 1.0,
    seed: Annotated[int, typer.Option("--seed", min=0, help="Random seed (>= 0).")] = 0,
    cpu_time: Annotated[bool, typer.Option(
        "--cpu-time", help="Measure --time-limit in CPU time of this process (a loaded "
        "machine then gives the search the same work as a quiet one), not wall-clock.")] = False,
) -> None:
    """Solve the Dubins TSP with disk neighbourhoods; print the tour as JSON."""
    import time

    import numpy as np

    from covis.cli._errors import check_coordinates, read_text_file
    from covis.errors import InputError
    from covis.planning.dtspn import parse_disk_instance, solve_dtspn

    if not math.isfinite(rho) or rho <= 0.0:
        raise InputError(f"must be a positive number, got {rho!r}", field="--rho")
    if not math.isfinite(time_limit) or time_limit <= 0.0:
        raise InputError(f"must be a positive number of seconds, got {time_limit!r}",
                         field="--time-limit")
    text = read_text_file(instance, what="DTSPN instance (text) file")
    centers, radii = parse_disk_instance(text, source=str(instance))
    for k in range(len(radii)):
        check_coordinates([*centers[k], radii[k]], source=str(instance), field=f"region {k}")
    check_coordinates([rho], source=None, field="--rho")
    tour = solve_dtspn(centers, radii, rho, time_limit_s=time_limit,
                       rng=np.random.default_rng(seed),
                       clock=time.process_time if cpu_time else time.perf_counter)
    print_json({
        "rho": rho,
        "length": tour.length,
        "tour": [
            {"region": int(r), "x": float(q[0]), "y": float(q[1]), "theta": float(q[2])}
            for r, q in zip(tour.order, tour.configs, strict=True)
        ],
    })
