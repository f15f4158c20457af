"""``auv-bag``: the suite's bag command, with the subcommands that need the controller and the sim.

    auv-bag info BAG [--json] [--check] [--recover]
    auv-bag play BAG [--rate R] [--topics T ...] [--clock] [--delay S] [--wait-for-subscribers S]
    auv-bag recover BAG [--out NEW] [--storage mcap|sqlite3]
    auv-bag plot BAG --out DIR [--params F] [--sim-params F] [--metrics FILE.json]
    auv-bag replay-controller BAG [--params F] [--overrides YAML] [--epoch-ns N] [--out F.npz] [--check]

``info``, ``play`` and ``recover`` are ``auv_msgs_py.bag_cli`` (layer 1, generic); this module adds
``replay-controller`` and ``plot`` to the same parser (:func:`add_commands`).

``replay-controller`` feeds the recorded odometry and plan through
``auv_controller.core.ControllerCore`` built as ``controller_node`` builds it and compares its
wrench and disturbance estimate with the recorded ones (bit for bit with the run's parameters;
``--overrides "{k3: 25.0}"`` tries new gains on old data).  ``plot`` rebuilds the mission's
time series (``auv_bringup.metrics`` layout) from the bag and draws ``auv_bringup.figures``.
Node parameters come from the bag's ``custom_data`` (``params/<node>``, ``controller_config``),
else from the mission's ``params/`` folder beside the bag, else from the package defaults.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from auv_msgs_py import bag_cli as generic
from auv_msgs_py.bag import bag_info, node_parameters_file, topic_in_bag
from auv_msgs_py.bag_types import BagError, BagInfo
from auv_msgs_py.cli_support import cli_main, output_path

__all__ = ['main', 'add_commands', 'replay_controller', 'bag_series', 'plot_bag', 'controller_parameters']


# ---------------------------------------------------------------------------------------------
# replay-controller: the recorded odometry and reference through the controller core


def parse_overrides(overrides: str | None) -> dict:
    """``--overrides``: a YAML mapping of controller settings (parameter names such as ``k3`` or
    ``los.lookahead``, or ``ControllerConfig`` entries), e.g. ``"{k3: 25.0, K0: 3.0}"``."""
    import yaml

    from auv_msgs_py.inputs import excerpt
    from auv_msgs_py.params import ParameterError
    from auv_msgs_py.yaml_files import parse_yaml
    if not overrides:
        return {}
    try:
        extra = parse_yaml(overrides)
    except yaml.YAMLError as exc:
        raise ParameterError(f'--overrides: not valid YAML ({str(exc).splitlines()[0]})') from None
    if not isinstance(extra, dict):
        raise ParameterError(f'--overrides: expected a YAML mapping like "{{k3: 25.0}}", got {excerpt(overrides)}')
    return extra


def controller_parameters(params_file=None, overrides=None) -> dict:
    """``controller_node`` parameters: its defaults, then ``params_file``, then ``overrides``
    (:func:`parse_overrides`) applied to its controller settings; validated as the node validates them."""
    from auv_controller.core import ConfigError
    from auv_controller.node import NODE_NAME, PARAMS
    from auv_controller.settings import as_config_overrides, config_from_settings, settings_from_config
    from auv_msgs_py.params import ParameterError, load_defaults, validate_value
    from auv_msgs_py.paths import config_file

    p = load_defaults(config_file('auv_controller', 'controller_node.yaml'), NODE_NAME)
    if params_file is not None:
        p.update(load_defaults(params_file, NODE_NAME))
    specs = {s.name: s for s in PARAMS}
    for name in list(p):
        if name in specs:
            p[name] = validate_value(specs[name], p[name])
    extra = parse_overrides(overrides)
    if extra:
        try:
            config = config_from_settings(p).merged(as_config_overrides(extra, '--overrides'), origin='--overrides')
            p.update(settings_from_config(config, origin='--overrides'))
        except ConfigError as exc:
            raise ParameterError(str(exc)) from None
    return p


def replay_controller(path, *, params_file=None, overrides=None, epoch_ns=None, namespace='',
                      recover=False) -> dict:
    """Feed a bag's odometry and reference through :class:`auv_controller.core.ControllerCore`.

    The core is built exactly as ``controller_node`` builds it (same parameters, vehicle model,
    limits, reference sampling, core clock).  Parameters: ``params_file``, else the bag's
    ``custom_data['params/controller_node']``, else ``<bag>/../params/controller_node.yaml``, else
    the package defaults; a ``custom_data['controller_config']`` (YAML of the run's effective
    ``ControllerConfig``) replaces the parameters' controller settings, so later edits of the
    defaults do not change the replay; ``overrides`` (:func:`parse_overrides`) go on top.  The core
    is stepped once per odometry stamp the node answered (a lockstep resend of a stamp is answered
    once).  Core time 0 is ``epoch_ns`` (the node's first odometry; default: ``controller_log.npz``
    next to the bag, else the bag's first odometry stamp).  Returns the replayed and recorded wrench
    and disturbance estimate per stamp, and their maximum absolute differences.
    """
    import numpy as np
    import yaml

    from auv_controller.core import ConfigError, ControllerConfig, ControllerCore
    from auv_controller.node import controller_vehicle
    from auv_controller.settings import as_config_overrides, config_from_settings, settings_from_config
    from auv_msgs_py import conversions, topics
    from auv_msgs_py.bag import read_bag
    from auv_msgs_py.params import ParameterError
    from auv_planner.reference import SampledReference
    from auv_sim.vehicle import VehicleError

    info = bag_info(path, recover=recover)
    names = {key: topic_in_bag(info, spec.name, namespace) for key, spec in
             (('odom', topics.ODOM), ('reference', topics.REFERENCE), ('wrench', topics.WRENCH),
              ('estimate', topics.DISTURBANCE_ESTIMATE))}
    for key in ('odom', 'reference'):
        if names[key] is None:
            wanted_name = '/'.join(p for p in (namespace.strip('/'), getattr(topics, key.upper()).name) if p)
            raise BagError(f'{path}: no {wanted_name} topic in the bag '
                           f'(topics: {", ".join(sorted(info.topics))}); cannot replay the controller')
    params_file, params_source = node_parameters_file(path, 'controller_node', info, params_file)
    explicit_params = params_file is not None
    p = controller_parameters(params_file, overrides)
    stored = info.custom_data.get('controller_config')
    extra = parse_overrides(overrides)
    try:
        if stored and not explicit_params:
            # The effective ControllerConfig of the run, stored by the recorder's owner: a record of
            # what ran, whatever the defaults installed now (and whatever the params say it was).
            from auv_msgs_py.yaml_files import parse_yaml
            try:
                doc = parse_yaml(stored)
            except yaml.YAMLError as exc:
                raise ParameterError(f'custom_data controller_config: not valid YAML ({exc})'.splitlines()[0]) \
                    from None
            config = ControllerConfig.from_dict(doc, origin='bag custom_data controller_config')
            config = config.merged(as_config_overrides(extra, '--overrides'), origin='--overrides')
            params_source += ' + bag custom_data controller_config'
        else:
            config = config_from_settings(p)
        settings = settings_from_config(config)
    except ConfigError as exc:
        raise ParameterError(str(exc)) from None
    try:
        vehicle = controller_vehicle(p)
    except VehicleError as exc:
        raise ParameterError(f'vehicle_file: {exc}') from None
    model, limits = vehicle.model, vehicle.limits
    world, body = p['world_frame'], p['body_frame']

    if epoch_ns is not None and not (0 <= epoch_ns <= info.end_ns):
        # core time 0 outside the bag's time: every replayed step would be at a nonsense core time
        raise ParameterError(f'--epoch-ns {epoch_ns}: must be a stamp within the bag, 0..{info.end_ns} ns')
    if epoch_ns is None:
        log = Path(path).parent / 'controller_log.npz'
        if log.is_file():
            with np.load(log) as z:
                if 'epoch_ns' in z and int(z['epoch_ns']) >= 0:
                    epoch_ns = int(z['epoch_ns'])

    wanted = [n for n in names.values() if n is not None]
    recorded = {'wrench': {}, 'estimate': {}}
    core = reference = plan = None
    ref_stamp = -1
    last_stamp = answered = -1
    replay = {}
    skipped = {'bad_odometry': 0, 'bad_reference': 0, 'resends': 0, 'before_reference': 0}
    # Subscribers see messages in their own order: the recorder may get the first odometry before
    # the plan although the controller got the plan first.  A reference that reached the recorder
    # before the controller's (last) answer to an odometry stamp was known to the controller when
    # it answered that stamp (it cannot run the core without one).
    msgs = list(read_bag(path, wanted, recover=recover))
    answer_at = {}
    for i, (topic, _, msg) in enumerate(msgs):
        if topic == names['wrench']:
            try:
                answer_at[conversions.stamp_to_ns(msg.header.stamp)] = i
            except conversions.ConversionError:
                pass
    refs = [i for i, (topic, _, _) in enumerate(msgs) if topic == names['reference']]
    next_ref = 0

    def take_reference(msg):
        nonlocal reference, ref_stamp, plan
        try:
            stamp = conversions.stamp_to_ns(msg.header.stamp)
            data = conversions.reference_to_arrays(msg, frame_id=world, joint_name=body)
            new = SampledReference(data.t_ns, data.poses, data.V, data.V_dot)
        except (conversions.ConversionError, ValueError):
            skipped['bad_reference'] += 1
            return
        if stamp >= ref_stamp:
            reference, ref_stamp, plan = new, stamp, None

    for i, (topic, _, msg) in enumerate(msgs):
        if topic == names['wrench'] or topic == names['estimate']:
            key = 'wrench' if topic == names['wrench'] else 'estimate'
            try:
                recorded[key][conversions.stamp_to_ns(msg.header.stamp)] = conversions.wrench_to_array(msg.wrench)
            except conversions.ConversionError:
                pass
        elif topic == names['reference']:
            continue  # taken in order below, at the odometry it applies to
        else:
            try:
                stamp = conversions.stamp_to_ns(msg.header.stamp)
                g, nu = conversions.odometry_to_state(msg, world_frame=world, body_frame=body)
            except conversions.ConversionError:
                skipped['bad_odometry'] += 1
                continue
            # the node's order: stamps going backwards are dropped; a stamp it has answered
            # already is a lockstep resend (answered again without running the core)
            if stamp < last_stamp:
                skipped['bad_odometry'] += 1
                continue
            if stamp == answered:
                skipped['resends'] += 1
                continue
            last_stamp = stamp
            if epoch_ns is None:
                epoch_ns = stamp
            limit = max(i, answer_at.get(stamp, i))
            while next_ref < len(refs) and refs[next_ref] < limit:
                take_reference(msgs[refs[next_ref]][2])
                next_ref += 1
            if reference is None:
                skipped['before_reference'] += 1
                continue
            if plan is None:
                plan = reference.on_clock(ref_stamp - epoch_ns)
            if core is None:
                core = ControllerCore(plan, model, limits, config, actuation=p['actuation'])
            elif core.trajectory is not plan:
                core.set_trajectory(plan)
            step = core.step((stamp - epoch_ns) * 1e-9, g, nu)
            replay[stamp] = (step.tau, step.d_hat, g, nu, step)
            answered = stamp
    if not replay:
        raise BagError(f'{path}: no odometry after a reference: nothing to replay')
    stamps = sorted(replay)
    tau = np.array([replay[s][0] for s in stamps])
    d_hat = np.array([replay[s][1] for s in stamps])
    steps = [replay[s_][4] for s_ in stamps]
    out = {'bag': str(path), 'epoch_ns': epoch_ns, 'steps': len(stamps), 'skipped': skipped,
           'params_source': params_source,
           'controller_overrides': yaml.safe_dump(extra, default_flow_style=True).strip() if extra else '{}',
           'controller_settings': settings,
           'stamps_ns': np.array(stamps, dtype=np.int64), 'tau': tau, 'd_hat': d_hat,
           'g': np.array([replay[s_][2] for s_ in stamps]), 'nu': np.array([replay[s_][3] for s_ in stamps]),
           'g_star': np.array([st.g_star for st in steps]), 'V_star': np.array([st.V_star for st in steps]),
           'V_star_dot': np.array([st.V_star_dot for st in steps]), 'V_ref': np.array([st.V_ref for st in steps]),
           'tau_demand': np.array([st.tau_demand for st in steps]),
           'saturated': np.array([st.saturated for st in steps], dtype=bool),
           '_reference': reference, '_ref_stamp_ns': ref_stamp, '_limits': limits, '_params': p, '_config': config,
           '_recorded_wrench': recorded['wrench'], '_recorded_estimate': recorded['estimate']}
    for key, series, label in (('wrench', tau, 'tau'), ('estimate', d_hat, 'd_hat')):
        common = [i for i, s in enumerate(stamps) if s in recorded[key]]
        rec = np.array([recorded[key][stamps[i]] for i in common]).reshape(-1, 6)
        diff = np.abs(series[common] - rec) if common else np.zeros((0, 6))
        out[f'recorded_{label}'] = rec
        out[f'compared_{label}'] = len(common)
        out[f'max_abs_diff_{label}'] = diff.max(axis=0).tolist() if common else None
        out[f'bit_identical_{label}'] = bool(common) and bool(np.array_equal(series[common], rec))
    if not (out['bit_identical_tau'] and out['bit_identical_d_hat']) and not overrides and not stored:
        out['hint'] = ('the bag stores no controller_config, so the replay used the controller settings of '
                       f'{params_source}; '
                       'if it changed since the run, give the run\'s settings with --params / --overrides')
    return out


def _cmd_replay_controller(args) -> int:
    import numpy as np

    res = replay_controller(args.bag, params_file=args.params, overrides=args.overrides, epoch_ns=args.epoch_ns,
                            namespace=args.namespace, recover=args.recover)
    if args.out:
        from auv_msgs_py.atomic import atomic_path
        out = args.out if str(args.out).endswith('.npz') else f'{args.out}.npz'     # np.savez's own naming
        with atomic_path(out, mkdir=False) as tmp:      # a missing folder is bad input, as before
            np.savez(tmp, stamps_ns=res['stamps_ns'], tau=res['tau'], d_hat=res['d_hat'])
    summary = {k: v for k, v in res.items() if not hasattr(v, 'shape') and not k.startswith('_')}
    print(json.dumps(summary, indent=2))
    if args.check and not (res['bit_identical_tau'] and res['bit_identical_d_hat']):
        print('auv-bag: replayed wrench or disturbance estimate differs from the recorded one', file=sys.stderr)
        return 1
    return 0


# ---------------------------------------------------------------------------------------------
# plot: the mission's figures from the bag alone


def bag_series(path, *, params_file=None, sim_params_file=None, recover=False) -> dict:
    """The mission's time series (``auv_bringup.metrics`` layout) from a bag.

    One sample per control step (each odometry stamp the controller answered), core time
    ``t`` [s] from the first odometry: ``g``, ``nu`` (recorded odometry), ``tau``, ``d_hat``
    (recorded wrench and estimate), ``g_star``, ``V_star``, ``V_star_dot``, ``V_ref``,
    ``tau_demand``, ``saturated`` (the controller core replayed on the recorded data, which
    reproduces the recorded wrench bit for bit), ``d`` (recorded ``sim/disturbance``, averaged
    over the plant steps of the interval that ends at ``t_k``, 0 at ``k = 0``) and ``d_smooth``
    (its sinusoid + constant part from the sim's disturbance settings).  Returns
    ``{'series', 'T_f', 'gd', 'g0', 'control_dt', 'limits', 'replay', 'name', 'seed'}``.
    """
    import numpy as np

    from auv_msgs_py import conversions, topics
    from auv_msgs_py.bag import read_bag
    from auv_msgs_py.params import load_defaults
    from auv_msgs_py.paths import config_file
    from auv_sim.disturbances import DisturbanceConfig, Disturbances

    info = bag_info(path, recover=recover)
    rep = replay_controller(path, params_file=params_file, recover=recover)
    stamps = rep['stamps_ns']
    epoch = rep['epoch_ns']
    K = len(stamps)
    S = {k: rep[k] for k in ('g', 'nu', 'g_star', 'V_star', 'V_star_dot', 'V_ref', 'tau_demand', 'saturated')}
    # t_k = k control_dt (the batch runner's and the mission's grid), k counted from the epoch.
    # control_dt: the controller's dt when it is the recorded step (exactly the run's float),
    # else the recorded step itself.
    control_dt = float(rep['_config'].dt)
    ctl_ns = int(round(control_dt * 1e9))
    if K > 1:
        step_ns = int(np.median(np.diff(stamps)))
        if step_ns != ctl_ns:
            control_dt, ctl_ns = step_ns * 1e-9, step_ns
    S['t'] = np.rint((stamps - epoch) / ctl_ns).astype(np.int64) * control_dt
    rec_w, rec_e = rep['_recorded_wrench'], rep['_recorded_estimate']
    S['tau'] = np.array([rec_w.get(int(s_), rep['tau'][i]) for i, s_ in enumerate(stamps)]).reshape(K, 6)
    S['d_hat'] = np.array([rec_e.get(int(s_), rep['d_hat'][i]) for i, s_ in enumerate(stamps)]).reshape(K, 6)

    sim_file, _ = node_parameters_file(path, 'sim_node', info, sim_params_file)
    sp = load_defaults(config_file('auv_sim', 'sim_node.yaml'), 'sim_node')
    if sim_file is not None:
        sp.update(load_defaults(sim_file, 'sim_node'))
    name = str(sp['disturbances'])
    dcfg = DisturbanceConfig.from_yaml(name) if name.endswith(('.yaml', '.yml')) else DisturbanceConfig.preset(name)
    h = float(sp['dt'])
    dt_ns = int(round(h * 1e9))
    clock0_ns = int(round(float(sp['clock_start']) * 1e9))
    dist = Disturbances(dcfg, seed=int(sp['seed']), dt=h)
    S['d'] = np.zeros((K, 6))
    S['d_smooth'] = np.zeros((K, 6))
    dist_topic = topic_in_bag(info, topics.SIM_DISTURBANCE.name)
    if dist_topic is not None:
        by_stamp = {}
        for _, _, msg in read_bag(path, [dist_topic], recover=recover):
            by_stamp[conversions.stamp_to_ns(msg.header.stamp)] = conversions.wrench_to_array(msg.wrench)
        d_stamps = np.array(sorted(by_stamp), dtype=np.int64)
        if d_stamps.size:
            d_vals = np.array([by_stamp[int(x)] for x in d_stamps])
            for k in range(1, K):
                sel = (d_stamps >= stamps[k - 1]) & (d_stamps < stamps[k])
                n = int(np.count_nonzero(sel))
                if n:
                    # d over the interval ending at t_k: the plant steps j of [t_{k-1}, t_k), each
                    # at the plant's own time j h (t0 = 0), summed in order as the mission does
                    S['d'][k] = np.sum(d_vals[sel], axis=0) / n
                    acc = np.zeros(6)
                    for x in d_stamps[sel]:
                        acc += dist.smooth_tuple(int(round((int(x) - clock0_ns) / dt_ns)) * h)
                    S['d_smooth'][k] = acc / n
    plan = rep['_reference'].on_clock(rep['_ref_stamp_ns'] - epoch)
    T_f, T_f_source = _plan_duration(path, info, plan, recover)
    plan.T_f = T_f
    # The goal: the planner's parameters (what it planned to), else the plan's last pose.
    gd, gd_source = rep['_reference'].g[-1], 'last reference sample'
    planner_file, planner_source = node_parameters_file(path, 'planner_node', info)
    if planner_file is not None:
        from auv_msgs_py import se3
        pp = load_defaults(planner_file, 'planner_node')
        if 'goal_position' in pp and 'goal_rpy' in pp:
            gd = se3.make_pose(se3.rpy_to_rotmat(np.asarray(pp['goal_rpy'], dtype=float)),
                               np.asarray(pp['goal_position'], dtype=float))
            gd_source = planner_source
    return {'series': S, 'T_f': T_f, 'gd': gd, 'g0': S['g'][0], 'control_dt': control_dt,
            'limits': rep['_limits'], 'replay': rep, 'trajectory': plan, 'sources': {
                'controller_params': rep['params_source'], 'T_f': T_f_source, 'goal': gd_source},
            'name': info.custom_data.get('scenario', Path(path).name), 'seed': int(sp['seed'])}


def _plan_duration(path, info: BagInfo, plan, recover: bool) -> tuple[float, str]:
    """The plan's ``T_f`` [s, core time]: the mission's ``plan.json`` beside the bag (exact), else
    the planner's ``/diagnostics`` (6 decimals), else the end of the recorded reference (on its grid)."""
    from auv_msgs_py import topics
    from auv_msgs_py.bag import read_bag

    doc = Path(path).resolve().parent / 'plan.json'
    if doc.is_file():
        try:
            d = json.loads(doc.read_text())
            return plan.offset_ns * 1e-9 + float(d['T_f']), str(doc)
        except (ValueError, KeyError, TypeError):
            pass
    diag = topic_in_bag(info, topics.DIAGNOSTICS.name)
    if diag is not None:
        found = None
        for _, _, msg in read_bag(path, [diag], recover=recover):
            for status in msg.status:
                if 'planner' in status.name:
                    values = {kv.key: kv.value for kv in status.values}
                    if 'T_f' in values:
                        found = values['T_f']
        if found is not None:
            try:
                return plan.offset_ns * 1e-9 + float(found), 'planner diagnostics'
            except ValueError:
                pass
    return plan.T_f, 'end of the recorded reference'


def plot_bag(path, out_dir, *, params_file=None, sim_params_file=None, recover=False):
    """Write ``auv_bringup.figures``' PNGs of a recorded mission into ``out_dir``; return
    ``(paths, metrics)``."""
    from types import SimpleNamespace

    from auv_bringup.figures import save_figures
    from auv_bringup.metrics import compute_metrics

    data = bag_series(path, params_file=params_file, sim_params_file=sim_params_file, recover=recover)
    if len(data['series']['t']) < 2:
        raise BagError(f'{path}: fewer than two control steps recorded: nothing to plot')
    metrics = compute_metrics(data['series'], data['gd'], data['T_f'], data['control_dt'])
    scenario = SimpleNamespace(name=data['name'], seed=data['seed'], g0=data['g0'], gd=data['gd'])
    result = SimpleNamespace(scenario=scenario, variant='from bag', plan=None, trajectory=data['trajectory'],
                             series=data['series'], metrics=metrics)
    return save_figures(result, out_dir, limits=data['limits']), metrics


def _cmd_plot(args) -> int:
    paths, metrics = plot_bag(args.bag, args.out, params_file=args.params, sim_params_file=args.sim_params,
                              recover=args.recover)
    for p in paths:
        print(p)
    if args.metrics:
        from auv_msgs_py.atomic import atomic_write
        atomic_write(Path(args.metrics), json.dumps(metrics, indent=2), mkdir=False)
    return 0


def add_commands(sub) -> None:
    """Add ``replay-controller`` and ``plot`` to ``auv-bag``'s subparsers."""
    s = sub.add_parser('replay-controller', help='run the recorded odometry and reference through the controller '
                       'core and compare with the recorded wrench and disturbance estimate')
    s.add_argument('bag')
    s.add_argument('--params', default=None, help='controller_node parameters file (default: the package defaults)')
    s.add_argument('--overrides', default=None, help='YAML mapping of controller settings, e.g. "{k3: 25.0}"')
    s.add_argument('--epoch-ns', type=int, default=None, help="core time 0 (default: controller_log.npz's, "
                   'else the first odometry stamp)')
    s.add_argument('--namespace', default='', help='namespace of the recorded topics')
    s.add_argument('--out', type=output_path, default=None, help='write the replayed series (.npz)')
    s.add_argument('--check', action='store_true', help='exit 1 unless bit-identical')
    s.add_argument('--recover', action='store_true')
    s.set_defaults(func=_cmd_replay_controller)

    s = sub.add_parser('plot', help="the mission's figures from the bag alone")
    s.add_argument('bag')
    s.add_argument('--out', type=output_path, required=True, help='folder for the PNGs')
    s.add_argument('--params', default=None, help='controller_node parameters file (default: from the bag)')
    s.add_argument('--sim-params', default=None, help='sim_node parameters file (default: from the bag)')
    s.add_argument('--metrics', type=output_path, default=None, help='also write the metrics as JSON here')
    s.add_argument('--recover', action='store_true')
    s.set_defaults(func=_cmd_plot)


@cli_main
def main(argv=None) -> int:
    """Console script ``auv-bag`` (exit status: ``auv_msgs_py.bag_cli.run``)."""
    return generic.run(argv, extensions=(add_commands,))


if __name__ == '__main__':
    raise SystemExit(main())
