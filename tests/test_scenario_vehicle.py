"""A scenario's ``vehicle:`` (issue 12): the one vehicle file of the run, in the batch runner and
the ROS mission alike; bad values are one-line named errors."""

from pathlib import Path

import numpy as np
import pytest

from auv_bringup.batch import make_models, make_plan, run_scenario
from auv_bringup.graph import scenario_parameters
from auv_bringup.mission import run_mission
from auv_bringup.scenario_fields import ScenarioError
from auv_bringup.scenarios import load_scenario, scenario_from_dict

PAPER_VEHICLE = Path(__file__).resolve().parents[1] / 'src' / 'auv_sim' / 'config' / 'remus100_paper.yaml'
SHORT = 10.0


def test_paper_model_scenario_names_the_paper_vehicle():
    sc = load_scenario('paper-model')
    assert Path(sc.vehicle) == PAPER_VEHICLE.resolve()
    assert load_scenario('paper').vehicle == ''                     # the default: remus100.yaml
    assert sc.with_changes(seed=4).vehicle == sc.vehicle            # survives the round trip


def test_batch_runner_uses_the_vehicle_for_plan_plant_and_controller():
    sc = load_scenario('paper-model')
    plant, ctl, limits = make_models(sc)
    for m in (plant, ctl):
        assert m.params.z_G == 0.0 and m.params.Yrdot == -1.93
    default_plant, _, _ = make_models(load_scenario('paper'))
    assert default_plant.params.z_G > 0.0
    plan = make_plan(sc)
    assert plan.trajectory.model.params.z_G == 0.0
    a = run_scenario(sc.with_changes(duration=SHORT), plan_result=plan)
    b = run_scenario(load_scenario('paper').with_changes(duration=SHORT))
    assert np.abs(a.series['g'][:, :3, 3] - b.series['g'][:, :3, 3]).max() > 1e-3      # it mattered


def test_ros_mission_gives_the_vehicle_to_every_node_and_matches_the_batch(tmp_path):
    sc = load_scenario('paper-model')
    params = scenario_parameters(sc, tmp_path)
    for node in ('planner_node', 'controller_node', 'sim_node'):
        assert params[node]['vehicle_file'] == sc.vehicle, node
    summary = run_mission('paper-model', tmp_path / 'm', duration=SHORT, progress=False, record_bag=False,
                          figures=False)
    b = run_scenario('paper-model', duration=SHORT)
    series = dict(np.load(tmp_path / 'm' / 'series.npz'))
    assert np.abs(series['g'][:, :3, 3] - b.series['g'][:, :3, 3]).max() < 1e-6
    assert summary['details']['final_position_error_m'] == pytest.approx(b.metrics['final_position_error_m'],
                                                                         abs=1e-6)


def test_bad_vehicle_is_a_named_one_line_error(tmp_path):
    base = load_scenario('paper').to_dict()
    with pytest.raises(ScenarioError, match=r"vehicle 'no_such.yaml' not found"):
        scenario_from_dict(dict(base, vehicle='no_such.yaml'), origin='x.yaml')
    with pytest.raises(ScenarioError, match='vehicle must be'):
        scenario_from_dict(dict(base, vehicle=3), origin='x.yaml')
    bad = tmp_path / 'bad_vehicle.yaml'
    bad.write_text('parameters: {W: 1.0}\n')
    with pytest.raises(ScenarioError, match='vehicle:.*missing parameter') as exc:
        scenario_from_dict(dict(base, vehicle=str(bad)), origin='x.yaml')
    assert '\n' not in str(exc.value)
    # relative to the scenario file's folder
    (tmp_path / 'v.yaml').write_text(PAPER_VEHICLE.read_text())
    scen = tmp_path / 'mine.yaml'
    scen.write_text('scenario: {name: mine, vehicle: v.yaml, goal: {xyz: [20, 0, 0]}, duration: 1.0, '
                    'control_dt: 0.05}\n')                      # (a scenario needs its goal: issue 11, item 12)
    assert Path(load_scenario(scen).vehicle) == (tmp_path / 'v.yaml').resolve()


def test_energy_weights_scenario_batch_and_ros_plan_alike(tmp_path):
    # planner.weights: energy is paper (10)-(11) for the scenario's vehicle: the batch runner plans
    # with plan(weights='energy'), the planner node gets the same six numbers.
    from auv_planner.extremals import energy_weights
    from auv_sim.vehicle import load_vehicle
    sc = load_scenario('paper-energy')
    assert sc.planner['weights'] == 'energy' and sc.with_changes(seed=1).planner['weights'] == 'energy'
    c = energy_weights(load_vehicle(None, 'underactuated').model.M, 'underactuated')
    assert scenario_parameters(sc, tmp_path)['planner_node']['weights'] == [float(x) for x in c]
    p_energy = make_plan(sc)
    p_numbers = make_plan(sc.with_changes(planner=dict(sc.planner, weights=[float(x) for x in c])))
    assert p_energy.trajectory.T_f == pytest.approx(p_numbers.trajectory.T_f, rel=1e-12)
    # the paper-model's vehicle has its own M, so its own weights
    pm = load_scenario('paper-model').with_changes(planner=dict(sc.planner, weights='energy'))
    c_pm = scenario_parameters(pm, tmp_path)['planner_node']['weights']
    assert c_pm != [float(x) for x in c]
    with pytest.raises(ScenarioError, match="planner.weights must be 6 numbers or 'energy'"):
        scenario_from_dict(dict(load_scenario('paper').to_dict(), planner={'weights': 'kinetic'}), origin='x.yaml')
