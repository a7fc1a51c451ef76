"""The P-I / P-P planes of a recorded run (`comm-planner plot-planes`, docs/nodes.md): the
comm_planes messages of an MCAP bag and their figure.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from comm_planner.errors import BagError


def read_planes(bag: str | Path, topic: str = '/comm_planes') -> list[dict[str, Any]]:
    """comm_planes messages of a recorded bag as dicts, in stamp order."""
    from rosbags.highlevel import AnyReader
    path = Path(bag)
    if not (path / 'metadata.yaml').is_file():
        raise BagError(f'{path}: not a rosbag2 folder (no metadata.yaml).')
    out: list[dict[str, Any]] = []
    try:
        read_into(out, path, topic, AnyReader)
    except BagError:
        raise
    except Exception as exc:  # noqa: BLE001 - rosbags and mcap raise their own types
        raise BagError(f'{path}: the recording cannot be read to its end ({type(exc).__name__}: '
                       f'{exc}); was it cut short (a run killed while recording, a copy '
                       'interrupted)? Record it again with comm-planner run --record.') from None
    out.sort(key=lambda d: d['t_s'])
    return out


def read_into(out: list[dict[str, Any]], path: Path, topic: str, reader_cls: Any) -> None:
    """Append every `topic` message of the bag at `path` to `out` as a dict."""
    with reader_cls([path]) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            raise BagError(f'{path}: no {topic} topic; record with comm-planner run --record.')
        for conn, _t, raw in reader.messages(connections=conns):
            m: Any = reader.deserialize(raw, conn.msgtype)
            d = {k: getattr(m, k) for k in ('pair_id', 'valid', 'pride', 'inquiry', 'prejudice',
                                            'pride_min', 'pride_max', 'inquiry_min',
                                            'inquiry_max', 'prejudice_min', 'prejudice_max',
                                            'pi_tendency', 'pi_intensity', 'pp_tendency',
                                            'pp_intensity')}
            d['t_s'] = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
            out.append(d)


def plot_planes(bag: str | Path, out: str | Path, topic: str = '/comm_planes'
                ) -> tuple[Path, int, int]:
    """Draw the planes of a recording (planes_figure) into `out`; (out, plane values, pairs)."""
    rows = [r for r in read_planes(bag, topic) if r['valid']]
    if not rows:
        raise BagError(f'{bag}: no valid comm_planes messages to plot.')
    fig = planes_figure(rows)
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    from comm_planner.io.files import save_figure
    save_figure(fig, path, dpi=120)
    return path, len(rows), len({r['pair_id'] for r in rows})


def planes_figure(rows: list[dict[str, Any]]) -> Any:
    """The P-I and P-P planes as in the paper's plane figure, and the values over time.

    Row 1: pride against inquiry (P-I) and against prejudice (P-P), each normalised by its
    bounds (the frame the tendency / intensity diagonals are defined in, core.planes), both
    diagonals drawn, the trajectory of each pair coloured by the time since its start.
    Row 2: pride, inquiry, prejudice over time (raw: pride [-], inquiry and prejudice [nats]).
    Row 3: the tendencies and intensities over time. `rows` as read_planes gives them (valid).
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np

    from comm_planner.core.planes import normalise
    fig, axes = plt.subplots(3, 2, figsize=(10, 12), layout='constrained',
                             gridspec_kw={'height_ratios': [3, 2, 2]})
    twins = [ax.twinx() for ax in axes[1]]   # inquiry / prejudice [nats] beside pride [-]
    pairs = sorted({r['pair_id'] for r in rows})
    sc = None
    for pair in pairs:
        rs = [r for r in rows if r['pair_id'] == pair]
        t = np.array([r['t_s'] for r in rs])
        t = t - t[0]
        p_n = np.array([normalise(r['pride'], r['pride_min'], r['pride_max']) for r in rs])
        for ax, key in zip(axes[0], ('inquiry', 'prejudice')):
            b_n = np.array([normalise(r[key], r[f'{key}_min'], r[f'{key}_max']) for r in rs])
            ax.plot(p_n, b_n, '-', lw=0.7, alpha=0.5, color='0.5')
            sc = ax.scatter(p_n, b_n, c=t, cmap='viridis', s=14, zorder=3)
            ax.annotate(f'{pair} start', (p_n[0], b_n[0]), fontsize=7)
        label = f' {pair}' if len(pairs) > 1 else ''
        for ax, twin, key in zip(axes[1], twins, ('inquiry', 'prejudice')):
            ax.plot(t, [r['pride'] for r in rs], label=f'pride{label}')
            twin.plot(t, [r[key] for r in rs], '--', color='C1', label=f'{key}{label}')
        for ax, name in zip(axes[2], ('pi', 'pp')):
            ax.plot(t, [r[f'{name}_tendency'] for r in rs], label=f'tendency{label}')
            ax.plot(t, [r[f'{name}_intensity'] for r in rs], '--', label=f'intensity{label}')
    panels = ((axes[0][0], 'inquiry', 'P-I plane', ('expression', 'elicitation')),
              (axes[0][1], 'prejudice', 'P-P plane', ('directive', 'compliance')))
    for ax, yk, name, ends in panels:
        ax.set_xlim(-0.05, 1.05)
        ax.set_ylim(-0.05, 1.05)
        ax.set_aspect('equal')
        ax.plot([0, 1], [0, 1], ':', color='0.6', lw=0.8)
        ax.plot([0, 1], [1, 0], ':', color='0.6', lw=0.8)
        ax.text(0.98, 0.02, f'{ends[0]} ->', ha='right', fontsize=8)
        ax.text(0.02, 0.98, f'<- {ends[1]}', va='top', fontsize=8)
        ax.set_xlabel('pride, normalised by its bounds')
        ax.set_ylabel(f'{yk}, normalised by its bounds')
        ax.set_title(name)
        ax.grid(alpha=0.3)
    titles = ('P-I values', 'P-P values', 'P-I diagonals', 'P-P diagonals')
    for ax, name in zip([*axes[1], *axes[2]], titles):
        ax.set_xlabel('time since the start of the pair [s]')
        ax.set_title(name)
        ax.axhline(0.0, color='0.6', lw=0.8)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc='upper left')
    for ax, twin, key in zip(axes[1], twins, ('inquiry', 'prejudice')):
        ax.set_ylabel('pride [-]')
        twin.set_ylabel(f'{key} [nats]')
        twin.legend(fontsize=7, loc='upper right')
    assert sc is not None, 'planes_figure needs at least one row'
    fig.colorbar(sc, ax=list(axes[0]), label='time since the start of the pair [s]',
                 shrink=0.8)
    return fig
