"""
Figures of the stiffness verification experiment (method.md eq. 16-21; article Fig. 9-10).

- `plot_forces`: measured and re-estimated forces over time, one panel per axis, like the
  article's Fig. 10. The re-estimated forces are eq. 21, F = K_c (X - X_ref) + offset with the
  fitted matrix (``StiffnessEstimate.predict_forces``).
- `plot_ellipses`: stiffness ellipses (eigen-decomposition) of commanded, estimated and true
  matrices, like the article's Fig. 9.

Matplotlib draws off-screen with the Agg canvas (no display, no global backend switch), so the
functions are safe in tests, on CI and in headless tools. `perturbation_figure_demo` writes
both figures from a short simulated run (``python -m vsa_ros.tools.figures OUT_DIR``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import math
import os
import sys

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse
import numpy as np
import numpy.typing as npt

from vsa_ros.core.estimation import ellipse, estimate_stiffness, orientation_error, relative_error

__all__ = ['perturbation_figure_demo', 'plot_ellipses', 'plot_forces']

_COLORS = {'commanded': 'tab:orange', 'estimated': 'tab:blue', 'true': 'tab:green'}


def _as_forces(values: npt.ArrayLike, name: str, n: int) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.shape != (n, 2):
        raise ValueError(f'{name} must have shape ({n}, 2) [N], got {array.shape}')
    return array


def _save(figure: Figure, path: str | os.PathLike[str], dpi: int) -> str:
    out = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(out))
    os.makedirs(directory, exist_ok=True)
    FigureCanvasAgg(figure)
    figure.savefig(out, dpi=dpi, format='png')
    return out


def plot_forces(times: npt.ArrayLike, measured: npt.ArrayLike, estimated: npt.ArrayLike,
                path: str | os.PathLike[str], title: str | None = None,
                stiffness: npt.ArrayLike | None = None,
                reference: npt.ArrayLike | None = None, dpi: int = 120) -> str:
    """
    Write a PNG of measured and re-estimated forces over time (article Fig. 10, eq. 21).

    Parameters
    ----------
    times : array_like, shape (N,)
        Sample times [s].
    measured : array_like, shape (N, 2)
        Measured forces (F_x, F_y) [N].
    estimated : array_like, shape (N, 2)
        Forces re-estimated from the fitted K_c (eq. 21) [N].
    path : str or path-like
        Output PNG file; parent directories are created.
    title : str, optional
        Figure title.
    stiffness : array_like, shape (2, 2), optional
        The fitted K_c [N/m], printed in the figure.
    reference : array_like, shape (2, 2), optional
        A reference K_c (true or commanded) [N/m], printed with the relative error.
    dpi : int
        Resolution.

    Returns
    -------
    str
        The path written.

    """
    t = np.asarray(times, dtype=float)
    if t.ndim != 1 or t.shape[0] < 2 or not np.all(np.isfinite(t)):
        raise ValueError(f'times must be a finite 1-D array of >= 2 samples, got {t.shape}')
    f_meas = _as_forces(measured, 'measured', t.shape[0])
    f_est = _as_forces(estimated, 'estimated', t.shape[0])
    figure = Figure(figsize=(9.0, 5.5))
    axes = figure.subplots(2, 1, sharex=True)
    for index, (ax, label) in enumerate(zip(axes, ('F_x', 'F_y'))):
        ax.plot(t, f_meas[:, index], color='0.55', linewidth=0.8, label='measured')
        ax.plot(t, f_est[:, index], color='tab:red', linewidth=1.2, linestyle='--',
                label='re-estimated (eq. 21)')
        ax.set_ylabel(f'${label[0]}_{label[2]}$ [N]')
        ax.grid(True, linewidth=0.3)
    axes[0].legend(loc='upper right', fontsize=8, ncol=2)
    axes[-1].set_xlabel('time [s]')
    residual = f_meas - f_est
    lines = [f'residual RMS {math.sqrt(float(np.mean(residual ** 2))):.3f} N']
    if stiffness is not None:
        k = np.asarray(stiffness, dtype=float)
        lines.append(f'K_est = [[{k[0, 0]:.1f}, {k[0, 1]:.1f}], [{k[1, 0]:.1f}, {k[1, 1]:.1f}]]'
                     ' N/m')
        if reference is not None:
            r = np.asarray(reference, dtype=float)
            lines.append(f'K_ref = [[{r[0, 0]:.1f}, {r[0, 1]:.1f}], [{r[1, 0]:.1f}, '
                         f'{r[1, 1]:.1f}]] N/m; error {100 * relative_error(r, k):.2f} %, '
                         f'orientation {orientation_error(r, k):.2f} deg')
    axes[0].set_title('\n'.join(lines), fontsize=8, loc='left')
    if title:
        figure.suptitle(title)
    figure.tight_layout()
    return _save(figure, path, dpi)


def plot_ellipses(matrices: Mapping[str, npt.ArrayLike], path: str | os.PathLike[str],
                  centre: Sequence[float] = (0.0, 0.0), title: str | None = None,
                  dpi: int = 120) -> str:
    """
    Write a PNG of stiffness ellipses (article Fig. 9).

    Each matrix is drawn as the ellipse whose semi-axes are its principal stiffnesses [N/m]
    along its eigenvectors (vsa_ros.core.estimation.ellipse), centred on ``centre``.

    Parameters
    ----------
    matrices : mapping of str to array_like, shape (2, 2)
        Label ('commanded', 'estimated', 'true', ...) to symmetric K_c [N/m].
    path : str or path-like
        Output PNG file.
    centre : sequence of 2 float
        Drawing centre, in N/m units of the axes.
    title : str, optional
        Figure title.
    dpi : int
        Resolution.

    Returns
    -------
    str
        The path written.

    """
    if not matrices:
        raise ValueError('matrices must hold at least one matrix')
    figure = Figure(figsize=(5.5, 5.5))
    ax = figure.subplots()
    extent = 0.0
    for index, (label, matrix) in enumerate(matrices.items()):
        semi_axes, angle = ellipse(matrix)
        color = _COLORS.get(label, f'C{index}')
        ax.add_patch(Ellipse(tuple(centre), 2 * max(semi_axes[0], 0.0),
                             2 * max(semi_axes[1], 0.0), angle=math.degrees(angle),
                             fill=False, color=color, linewidth=1.5,
                             label=f'{label}: {semi_axes[0]:.0f} / {semi_axes[1]:.0f} N/m, '
                             f'{math.degrees(angle):.1f} deg'))
        extent = max(extent, float(np.max(np.abs(semi_axes))))
    ax.set_xlim(centre[0] - 1.1 * extent, centre[0] + 1.1 * extent)
    ax.set_ylim(centre[1] - 1.1 * extent, centre[1] + 1.1 * extent)
    ax.set_aspect('equal')
    ax.set_xlabel('X stiffness axis [N/m]')
    ax.set_ylabel('Y stiffness axis [N/m]')
    ax.grid(True, linewidth=0.3)
    ax.legend(loc='upper left', fontsize=8)
    if title:
        ax.set_title(title)
    figure.tight_layout()
    return _save(figure, path, dpi)


def perturbation_figure_demo(out_dir: str | os.PathLike[str], duration: float = 8.0,
                             seed: int = 0) -> dict[str, object]:
    """
    Simulate a perturbation run, estimate K_c and write both figures.

    The arm is the article's 4 x 0.1 m at the initial configuration of case T2-4 with every
    joint at 12 N*m/rad; the perturber moves at most 1 cm each way, the F/T sensor has
    0.05 N noise and a drawn bias.

    Parameters
    ----------
    out_dir : str or path-like
        Directory for ``forces.png`` and ``ellipses.png``.
    duration : float
        Simulated perturbation time [s].
    seed : int
        Seed of the motion and the sensor.

    Returns
    -------
    dict
        ``forces_png``, ``ellipses_png``, ``true`` and ``estimated`` K_c [N/m],
        ``relative_error`` and ``orientation_error_deg``.

    """
    # Imported here: the figure functions must not need the simulator.
    from vsa_ros.sim.arm import SimulatedArm
    from vsa_ros.sim.perturber import (
        ContactModel,
        ForceTorqueSensor,
        Perturber,
        RandomPerturbation,
    )

    arm = SimulatedArm.create(joint_positions=[0.3224, 0.0336, 0.3768, 1.3664],
                              joint_stiffness=12.0)
    motion = RandomPerturbation(arm.ee_position(), amplitude=0.01, seed=seed)
    arm.perturber = Perturber(motion, ContactModel(), ForceTorqueSensor(seed=seed + 1))
    record = arm.record_perturbation(duration)
    estimate = estimate_stiffness(record.positions, record.forces)
    k_true = record.true_stiffness_start
    forces_png = plot_forces(record.times, record.forces,
                             estimate.predict_forces(record.positions),
                             os.path.join(out_dir, 'forces.png'),
                             title='Perturbation: measured and re-estimated forces',
                             stiffness=estimate.matrix, reference=k_true)
    ellipses_png = plot_ellipses({'true': k_true, 'estimated': estimate.matrix},
                                 os.path.join(out_dir, 'ellipses.png'),
                                 title='Cartesian stiffness ellipses')
    return {'forces_png': forces_png, 'ellipses_png': ellipses_png, 'true': k_true,
            'estimated': estimate.matrix,
            'relative_error': relative_error(k_true, estimate.matrix),
            'orientation_error_deg': orientation_error(k_true, estimate.matrix)}


if __name__ == '__main__':
    summary = perturbation_figure_demo(sys.argv[1] if len(sys.argv) > 1 else 'out/figures')
    sys.stdout.write(f'{summary}\n')
