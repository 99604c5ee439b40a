"""
The figures of `vsa_demo`, after the article's: Fig. 5, 6, 10 and 11 (PNG, matplotlib Agg).

Each function takes plain arrays, draws one figure and writes it to ``path``; none reads a clock
or talks to ROS, so they can be called on data from any source.

- `plot_actuator_tracking` (Fig. 5): feed-forward tracking of a position and stiffness reference
  with the static model (eq. 4-5) and with the learned LWPR model.
- `plot_arm_tracking` (Fig. 5 over ROS): the same for every joint of the arm, true position and
  stiffness against the reference, one column per joint.
- `plot_relearning` (Fig. 6): stiffness tracking error before a spring change, right after it, and
  after each incremental learning pass.
- `plot_forces` (Fig. 10): measured forces against the forces re-estimated from the fitted K_c
  (eq. 21).
- `plot_arm_ellipses` (Fig. 11): the arm in its shaped configuration with the commanded, true and
  estimated stiffness ellipses at the end effector.

"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

import matplotlib

matplotlib.use('Agg')

from matplotlib import pyplot as plt  # noqa: E402 - the backend must be chosen first
from matplotlib.patches import Ellipse  # noqa: E402
import numpy as np  # noqa: E402
import numpy.typing as npt  # noqa: E402

from vsa_ros.core.estimation import ellipse  # noqa: E402

ArrayLike = npt.ArrayLike

#: Colours of the stiffness sources, the same in every figure.
COLORS = {'commanded': '#1f77b4', 'true': '#2ca02c', 'estimated': '#d62728',
          'static': '#ff7f0e', 'lwpr': '#1f77b4', 'reference': '#444444'}
DPI = 110


def _save(figure: plt.Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=DPI)
    plt.close(figure)
    return path


def plot_actuator_tracking(path: str | Path, time: ArrayLike, position_reference: ArrayLike,
                           stiffness_reference: ArrayLike,
                           runs: Mapping[str, tuple[ArrayLike, ArrayLike]],
                           title: str = '') -> Path:
    """
    Draw feed-forward tracking of one actuator (article Fig. 5).

    Parameters
    ----------
    path : str or Path
        PNG file to write.
    time : array_like, shape (n,)
        Sample times [s].
    position_reference, stiffness_reference : array_like, shape (n,)
        Shaft position [rad] and joint stiffness [N*m/rad] references.
    runs : mapping
        Label (e.g. ``'static model'``, ``'LWPR'``) -> (measured position [rad], true stiffness
        [N*m/rad]), each shape (n,).
    title : str
        Figure title.

    """
    t = np.asarray(time, dtype=float)
    figure, (ax_position, ax_stiffness) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    ax_position.plot(t, np.degrees(position_reference), color=COLORS['reference'], lw=2.0,
                     ls='--', label='reference')
    ax_stiffness.plot(t, stiffness_reference, color=COLORS['reference'], lw=2.0, ls='--',
                      label='reference')
    palette = [COLORS['static'], COLORS['lwpr'], '#9467bd', '#8c564b']
    for (label, (position, stiffness)), color in zip(runs.items(), palette):
        ax_position.plot(t, np.degrees(position), color=color, lw=1.2, label=label)
        ax_stiffness.plot(t, stiffness, color=color, lw=1.2, label=label)
    ax_position.set_ylabel('shaft position [deg]')
    ax_stiffness.set_ylabel('joint stiffness [N m/rad]')
    ax_stiffness.set_xlabel('time [s]')
    for axis in (ax_position, ax_stiffness):
        axis.grid(True, alpha=0.3)
    # One legend under the axes, so no curve hides behind it.
    handles, labels = ax_position.get_legend_handles_labels()
    figure.legend(handles, labels, loc='lower center', fontsize=8, ncol=1, frameon=False)
    figure.suptitle(title or 'Feed-forward tracking of one actuator (cf. article Fig. 5)')
    figure.tight_layout(rect=(0.0, 0.04 + 0.035 * len(labels), 1.0, 1.0))
    return _save(figure, path)


def plot_arm_tracking(path: str | Path, runs: Mapping[str, Mapping[str, ArrayLike]],
                      joint_names: Sequence[str], title: str = '') -> Path:
    """
    Draw every joint's tracking over ROS, one column per joint (article Fig. 5 over ROS).

    Top: the true shaft position's error from the reference (the reference itself, tens of
    degrees, would hide it); bottom: true and reference joint stiffness.

    Parameters
    ----------
    path : str or Path
        PNG file to write.
    runs : mapping
        Label (e.g. ``'static'``, ``'learned'``) -> run with ``time`` [s], shape (n,),
        ``position_reference`` [rad] and ``stiffness_reference`` [N*m/rad], shape (n,),
        ``position`` [rad] and ``stiffness`` [N*m/rad], shape (n, joints), and
        ``position_rms`` [rad], ``stiffness_rms`` [N*m/rad], shape (joints,). Runs may have
        different sample times.
    joint_names : sequence of str
        Column titles.
    title : str
        Figure title.

    """
    n = len(joint_names)
    figure, axes = plt.subplots(2, n, figsize=(3.4 * n + 1, 6.2), sharex=True, squeeze=False)
    palette = {'static': COLORS['static'], 'learned': COLORS['lwpr']}
    first = next(iter(runs.values()))
    for j, name in enumerate(joint_names):
        ax_position, ax_stiffness = axes[0, j], axes[1, j]
        ax_position.axhline(0.0, color=COLORS['reference'], lw=1.0, ls='--')
        ax_stiffness.plot(first['time'], first['stiffness_reference'],
                          color=COLORS['reference'], lw=2.0, ls='--', label='reference')
        for label, run in runs.items():
            color = palette.get(label, '#9467bd')
            position_rms = np.degrees(np.asarray(run['position_rms'])[j])
            stiffness_rms = np.asarray(run['stiffness_rms'])[j]
            error = np.asarray(run['position'])[:, j] - np.asarray(run['position_reference'])
            ax_position.plot(run['time'], np.degrees(error), color=color, lw=1.1,
                             label=f'{label}: {position_rms:.2f} deg RMS')
            ax_stiffness.plot(run['time'], np.asarray(run['stiffness'])[:, j], color=color,
                              lw=1.1, label=f'{label}: {stiffness_rms:.2f} N m/rad RMS')
        ax_position.set_title(name, fontsize=10)
        ax_stiffness.set_xlabel('time [s]')
        for axis in (ax_position, ax_stiffness):
            axis.grid(True, alpha=0.3)
            axis.legend(loc='lower left', fontsize=7, frameon=False)
    axes[0, 0].set_ylabel('position error, true - reference [deg]')
    axes[1, 0].set_ylabel('joint stiffness [N m/rad]')
    figure.suptitle(title or 'Feed-forward tracking of every joint over ROS (cf. article Fig. 5)')
    figure.tight_layout()
    return _save(figure, path)


def plot_relearning(path: str | Path, labels: Sequence[str], stiffness_rms: ArrayLike,
                    position_rms: ArrayLike | None = None, baseline: float | None = None,
                    title: str = '',
                    series: Sequence[Mapping[str, ArrayLike]] | None = None) -> Path:
    """
    Draw the tracking error around a spring change and the relearning passes (article Fig. 6).

    Parameters
    ----------
    path : str or Path
        PNG file to write.
    labels : sequence of str
        One label per evaluation (e.g. ``'before change'``, ``'after change'``, ``'pass 1'``).
    stiffness_rms : array_like, shape (n,)
        Stiffness RMS tracking error of each evaluation [N*m/rad].
    position_rms : array_like, shape (n,), optional
        Position RMS tracking error of each evaluation [rad].
    baseline : float, optional
        Level to return to (e.g. 1.2 x the error before the change) [N*m/rad], drawn dashed.
    title : str
        Figure title.
    series : sequence of mapping, optional
        One tracking run per evaluation, each with ``time`` [s], ``stiffness_reference`` and
        ``stiffness`` [N*m/rad] and ``position_error`` [rad], shape (m,): drawn one after the
        other on a common time axis above the bars.

    """
    x = np.arange(len(labels))
    n_axes = 2 if position_rms is not None else 1
    if series is None:
        figure, axes = plt.subplots(1, n_axes, figsize=(5 * n_axes + 1, 4.2), squeeze=False)
        bar_axes = axes[0]
    else:
        figure = plt.figure(figsize=(12, 9))
        grid = figure.add_gridspec(3, n_axes, height_ratios=(1.0, 0.8, 1.1))
        ax_stiffness = figure.add_subplot(grid[0, :])
        ax_error = figure.add_subplot(grid[1, :], sharex=ax_stiffness)
        bar_axes = [figure.add_subplot(grid[2, i]) for i in range(n_axes)]
        offset = 0.0
        for i, (label, run) in enumerate(zip(labels, series)):
            t = np.asarray(run['time'], dtype=float) + offset
            color = (COLORS['lwpr'], COLORS['estimated'])[i] if i < 2 else COLORS['true']
            ax_stiffness.plot(t, run['stiffness_reference'], color=COLORS['reference'], lw=1.5,
                              ls='--', label='reference' if i == 0 else None)
            ax_stiffness.plot(t, run['stiffness'], color=color, lw=1.0)
            ax_error.plot(t, np.degrees(run['position_error']), color=color, lw=1.0)
            for axis in (ax_stiffness, ax_error):
                axis.axvline(offset, color='#999999', lw=0.8, ls=':')
            ax_stiffness.text(offset + 0.5, 1.0, label, fontsize=8, va='bottom',
                              transform=ax_stiffness.get_xaxis_transform())
            offset = float(t[-1]) + float(np.median(np.diff(t)))
        ax_stiffness.set_ylabel('joint stiffness [N m/rad]')
        ax_stiffness.legend(loc='upper right', fontsize=8)
        ax_error.set_ylabel('position error [deg]')
        ax_error.set_xlabel('time, one tracking run per evaluation [s]')
        for axis in (ax_stiffness, ax_error):
            axis.grid(True, alpha=0.3)
    ax = bar_axes[0]
    bars = ax.bar(x, stiffness_rms, color=[COLORS['lwpr'] if i == 0 else
                                           (COLORS['estimated'] if i == 1 else COLORS['true'])
                                           for i in range(len(labels))])
    ax.bar_label(bars, fmt='%.2f', fontsize=8)
    if baseline is not None:
        ax.axhline(baseline, color=COLORS['reference'], ls='--', lw=1.0,
                   label=f'1.2 x before change ({baseline:.2f})')
        ax.legend(loc='upper right', fontsize=8)
    ax.set_xticks(x, labels, rotation=20, ha='right', fontsize=8)
    ax.set_ylabel('stiffness RMS error [N m/rad]')
    ax.grid(True, axis='y', alpha=0.3)
    if position_rms is not None:
        ax = bar_axes[1]
        bars = ax.bar(x, np.degrees(position_rms), color='#7f7f7f')
        ax.bar_label(bars, fmt='%.2f', fontsize=8)
        ax.set_xticks(x, labels, rotation=20, ha='right', fontsize=8)
        ax.set_ylabel('position RMS error [deg]')
        ax.grid(True, axis='y', alpha=0.3)
    figure.suptitle(title or 'Relearning after a spring change (cf. article Fig. 6)')
    figure.tight_layout()
    return _save(figure, path)


def plot_forces(path: str | Path, time: ArrayLike, measured: ArrayLike, re_estimated: ArrayLike,
                title: str = '') -> Path:
    """
    Draw measured and re-estimated end-effector forces over time (article Fig. 10, eq. 21).

    Parameters
    ----------
    path : str or Path
        PNG file to write.
    time : array_like, shape (n,)
        Sample times [s].
    measured : array_like, shape (n, 2)
        Measured forces (F_x, F_y) [N].
    re_estimated : array_like, shape (n, 2)
        Forces predicted from the estimated K_c [N].
    title : str
        Figure title.

    Raises
    ------
    ValueError
        If `time` is not 1-D or a force array is not of shape (n, 2); nothing is written.

    """
    t = np.asarray(time, dtype=float)
    measured = np.asarray(measured, dtype=float)
    re_estimated = np.asarray(re_estimated, dtype=float)
    if t.ndim != 1:
        raise ValueError(f'time must be 1-D [s], got shape {t.shape}')
    for name, forces in (('measured', measured), ('re_estimated', re_estimated)):
        if forces.shape != (t.shape[0], 2):
            raise ValueError(f'{name} must have shape ({t.shape[0]}, 2) [N], got {forces.shape}')
    figure, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for index, (axis, name) in enumerate(zip(axes, ('F_x', 'F_y'))):
        axis.plot(t, measured[:, index], color=COLORS['reference'], lw=0.8, label='measured')
        axis.plot(t, re_estimated[:, index], color=COLORS['estimated'], lw=1.2, ls='--',
                  label='re-estimated (eq. 21)')
        rms = float(np.sqrt(np.mean((measured[:, index] - re_estimated[:, index]) ** 2)))
        axis.set_ylabel(f'${name[0]}_{name[2]}$ [N]')
        axis.set_title(f'{name}: residual RMS {rms:.3f} N', fontsize=9)
        axis.grid(True, alpha=0.3)
        axis.legend(loc='upper right', fontsize=8)
    axes[-1].set_xlabel('time [s]')
    figure.suptitle(title or 'Measured and re-estimated forces (cf. article Fig. 10)')
    figure.tight_layout()
    return _save(figure, path)


def _ellipse_patch(centre: np.ndarray, matrix: np.ndarray, scale: float, color: str,
                   label: str, style: str) -> Ellipse:
    semi_axes, angle = ellipse(matrix)
    return Ellipse(tuple(centre), width=2.0 * scale * semi_axes[0],
                   height=2.0 * scale * semi_axes[1], angle=float(np.degrees(angle)),
                   fill=False, edgecolor=color, lw=1.8, ls=style, label=label)


def plot_arm_ellipses(path: str | Path,
                      panels: Sequence[Mapping[str, object]],
                      title: str = '') -> Path:
    """
    Draw the arm with its stiffness ellipses at the end effector (article Fig. 11).

    Parameters
    ----------
    path : str or Path
        PNG file to write.
    panels : sequence of mapping
        One panel per shaping case, with keys ``'title'`` (str), ``'points'`` (array (n+1, 2):
        base, joints and end effector [m], e.g. `PlanarArm.joint_positions`), and
        ``'matrices'``: mapping of source (``'commanded'``, ``'true'``, ``'estimated'``) to a
        2x2 K_c [N/m]. The ellipses' semi-axes are the principal stiffnesses, drawn at a common
        scale (the largest semi-axis of all panels is a third of the arm's reach).
    title : str
        Figure title.

    """
    largest = max((float(np.max(np.abs(np.linalg.eigvalsh(np.asarray(m, dtype=float)))))
                   for panel in panels for m in panel['matrices'].values()), default=1.0)
    reach = max(float(np.sum(np.linalg.norm(np.diff(np.asarray(panel['points']), axis=0),
                                            axis=1))) for panel in panels)
    scale = reach / 3.0 / largest
    figure, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 6), squeeze=False)
    styles = {'commanded': '-', 'true': '--', 'estimated': ':'}
    for axis, panel in zip(axes[0], panels):
        points = np.asarray(panel['points'], dtype=float)
        axis.plot(points[:, 0], points[:, 1], '-', color='#555555', lw=4, solid_capstyle='round',
                  zorder=1)
        axis.plot(points[:-1, 0], points[:-1, 1], 'o', color='white', mec='#222222', ms=9,
                  zorder=2, label='joints (VSAs)')
        axis.plot(points[-1, 0], points[-1, 1], 's', color='#222222', ms=6, zorder=3,
                  label='end effector')
        for source, matrix in panel['matrices'].items():
            m = np.asarray(matrix, dtype=float)
            axis.add_patch(_ellipse_patch(points[-1], m, scale, COLORS.get(source, 'k'),
                                          f'{source} K_c', styles.get(source, '-.')))
        axis.set_aspect('equal')
        margin = 0.05
        xs = np.concatenate([points[:, 0], points[-1:, 0] + [-reach / 3, reach / 3]])
        ys = np.concatenate([points[:, 1], points[-1:, 1] + [-reach / 3, reach / 3]])
        axis.set_xlim(xs.min() - margin, xs.max() + margin)
        axis.set_ylim(min(ys.min(), 0.0) - margin, ys.max() + margin)
        axis.set_xlabel('x [m]')
        axis.set_ylabel('y [m]')
        axis.grid(True, alpha=0.3)
        axis.set_title(str(panel.get('title', '')), fontsize=10)
        axis.legend(loc='lower left', fontsize=8)
    figure.suptitle(title or 'Arm and end-effector stiffness ellipses (cf. article Fig. 11); '
                    f'semi-axes = principal stiffness, {1e3 * scale:.2f} mm per N/m', fontsize=10)
    figure.tight_layout()
    return _save(figure, path)
