"""The Foxglove layout of the suite, built with the SDK's typed layout classes (foxglove.layouts).

`config/foxglove/comm_planner.layout.json` is this module's output (regenerate it with
`python -m comm_planner.nodes.foxglove_layout config/foxglove/comm_planner.layout.json`; the
tests check that the shipped file is current and that every message path in it names a field
of the suite's messages). Import it in Foxglove with Layouts -> Import from file, live
(`comm-planner run --foxglove`, then Open connection ws://localhost:8765) or on a recording
(`comm-planner run --record DIR`, then open DIR/*.mcap).

Panels (topics as the suite publishes them without a namespace):
  Road        3D panel in frame `road`: vehicles, candidate lattice, object responses, chosen
              path (the planner's `/markers`) and `/planned_path`.
  Planes      3D panel in frame `comm_planes`: the P-I and P-P squares with the current point
              (the monitor's `/markers`); a second panel because the suite publishes no
              transform between the two frames.
  P-I / P-P   Plot panels of pride, inquiry, prejudice (plan and observed) over time.
  Diagonals   Plot of the tendencies and intensities (core.planes) over time.
  Status      Indicator of the planner's level, State Transitions of every node's level and of
              the plane values' validity.
  Beliefs     Plot panels in index mode: prior and posterior of theta_md and theta_THWF of the
              latest Beliefs message (the belief histograms).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, Literal

from comm_planner.resources import config_path

LAYOUT_FILE = config_path('foxglove/comm_planner.layout.json')
NODE_NAMES = ('perception_replay', 'belief_updater', 'planner', 'comm_monitor',
              'foxglove_bridge')
LEVEL_COLOURS = (('0', '#3cb44b', 'OK'), ('1', '#ffc107', 'WARN'), ('2', '#e6194b', 'ERROR'))


def build_layout() -> Any:   # foxglove.layouts.Layout (foxglove is an optional import)
    import foxglove.layouts as fl

    def series(path: str, label: str, **kw: Any) -> fl.PlotSeries:
        return fl.PlotSeries(value=path, label=label, enabled=True,
                             timestamp_method='headerStamp', **kw)

    def plot(title: str, paths: list[fl.PlotSeries], y_label: str) -> fl.PlotPanel:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=paths, show_legend=True, legend_display='floating', is_synced=True,
            x_axis_val='timestamp', y_axis_label=y_label))

    def histogram(title: str, belief: str) -> fl.PlotPanel:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=f'/beliefs.{belief}.prior[:]', label='prior',
                                 enabled=True, line_style='dashed'),
                   fl.PlotSeries(value=f'/beliefs.{belief}.posterior[:]', label='posterior',
                                 enabled=True)],
            x_axis_val='index', x_axis_label='bin', y_axis_label='probability',
            min_y_value=0.0, show_legend=True, legend_display='floating'))

    def view(title: str, frame: str, topics: dict) -> fl.ThreeDeePanel:
        return fl.ThreeDeePanel(title=title, config=fl.ThreeDeeConfig(
            follow_tf=frame, follow_mode='follow-none', topics=topics,
            camera_state=fl.ThreeDeeCameraState(perspective=False, distance=60.0, phi=0.0,
                                                theta_offset=90.0)))

    def split(direction: Literal['row', 'column'], *items: tuple[float, Any]
              ) -> fl.SplitContainer:
        return fl.SplitContainer(direction=direction, items=[
            fl.SplitItem(proportion=p, content=c) for p, c in items])

    markers = fl.BaseRendererRosMarkerTopicSettings(visible=True)
    road = view('Road: vehicles, lattice, chosen path', 'road', {
        '/markers': markers, '/planned_path': fl.BaseRendererPosesTopicSettings(visible=True)})
    planes_view = view('P-I and P-P planes (normalised by the bounds)', 'comm_planes',
                       {'/markers': markers})
    pi = plot('P-I plane values', [series('/comm_planes.pride', 'pride'),
                                   series('/comm_planes.inquiry', 'inquiry [nats]')], 'value')
    pp = plot('P-P plane values', [
        series('/comm_planes.pride', 'pride'),
        series('/comm_planes.prejudice', 'prejudice (plan) [nats]'),
        series('/beliefs.prejudice_nats', 'prejudice (observed) [nats]', line_style='dotted')],
        'value')
    diagonals = plot('Tendencies and intensities', [
        series('/comm_planes.pi_tendency', 'P-I tendency'),
        series('/comm_planes.pi_intensity', 'P-I intensity', line_style='dashed'),
        series('/comm_planes.pp_tendency', 'P-P tendency'),
        series('/comm_planes.pp_intensity', 'P-P intensity', line_style='dashed')],
        'normalised')
    indicator = fl.IndicatorPanel(title='Planner status', config=fl.IndicatorConfig(
        path='/status{node=="planner"}.level', style='background',
        rules=[fl.IndicatorRule(operator='=', raw_value=v, color=c, label=f'planner {lab}')
               for v, c, lab in LEVEL_COLOURS],
        fallback_color='#808080', fallback_label='no planner status'))
    transitions = fl.StateTransitionsPanel(title='Node status levels, valid plane values',
                                           config=fl.StateTransitionsConfig(
        paths=[fl.StateTransitionsSeries(value=f'/status{{node=="{n}"}}.level', label=n,
                                         enabled=True, timestamp_method='headerStamp')
               for n in NODE_NAMES]
        + [fl.StateTransitionsSeries(value='/comm_planes.valid', label='planes valid',
                                     enabled=True, timestamp_method='headerStamp')],
        is_synced=True, show_points=True))
    beliefs = split('row', (1, histogram('Belief over theta_md (object about the ego)',
                                         'theta_md')),
                    (1, histogram('Belief over theta_THWF (ego about the object)',
                                  'theta_thwf')))
    content = split(
        'row',
        (3, split('column', (3, road), (2, planes_view))),
        (2, split('column', (1, pi), (1, pp), (1, diagonals),
                  (1, split('row', (1, indicator), (3, transitions))), (1, beliefs))))
    return fl.Layout(content=content)


def layout_json() -> str:
    """The layout as the shipped file holds it (indented, keys in the SDK's order)."""
    return json.dumps(json.loads(build_layout().to_json()), indent=2) + '\n'


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    out = Path(args[0]) if args else LAYOUT_FILE
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(layout_json())
    print(f'wrote {out}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
