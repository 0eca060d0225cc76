"""The recorder's read-back of the nodes' settings, and what a bag without it says.

A lost answer is asked again; a bag without the read-back still tells the analysis what the
nodes were started with, never a made-up default.
"""

import json

from rclpy.parameter import Parameter
from rclpy.task import Future

from ilc_ros.bag.trials import recorded_settings
from ilc_ros.ros import recorder as recorder_module
from ilc_ros.ros.recorder import TrialRecorderNode
from ilc_ros.systems import kuc1991


class Service:
    """A GetParameters client whose first ``lose`` requests are never answered."""

    def __init__(self, lose):
        self.lose, self.calls, self.removed = lose, [], []

    def service_is_ready(self):
        return True

    def call_async(self, request):
        from rcl_interfaces.msg import ParameterType, ParameterValue
        from rcl_interfaces.srv import GetParameters
        future = Future()
        self.calls.append(future)
        if len(self.calls) > self.lose:
            values = [ParameterValue(type=ParameterType.PARAMETER_STRING, string_value='x')
                      for _ in request.names]
            future.set_result(GetParameters.Response(values=values))
        return future

    def remove_pending_request(self, future):
        self.removed.append(future)


def test_an_unanswered_settings_request_is_made_again(ros, tmp_path, monkeypatch):
    rec = ros.add(TrialRecorderNode(context=ros.context, parameter_overrides=[
        Parameter('bag_path', value=str(tmp_path / 'bag')), Parameter('system', value='kuc1991')]))
    rec._settings_timer.cancel()
    now = [1000.0]
    monkeypatch.setattr(recorder_module.time, 'monotonic', lambda: now[0])
    exe = kuc1991.SYSTEM.node('controller').executable
    lost = Service(lose=1)
    for name, call in rec._settings_calls.items():
        call.client = lost if name == exe else Service(lose=0)
    rec._fetch_settings()
    assert len(lost.calls) == 1 and not lost.calls[0].done()
    now[0] += 0.5 * recorder_module.SETTINGS_ANSWER_TIMEOUT
    rec._fetch_settings()
    assert len(lost.calls) == 1 and not lost.removed          # still waiting on it
    now[0] += recorder_module.SETTINGS_ANSWER_TIMEOUT
    rec._fetch_settings()
    assert lost.removed == [lost.calls[0]] and len(lost.calls) == 2
    assert rec.settings_recorded
    settings = json.loads(rec.writer.custom_data[f'{exe}.parameters'])
    assert set(settings) == {s.name for s in kuc1991.SYSTEM.node('controller').table}


def test_without_a_read_back_the_start_up_settings_are_used():
    resolved = ('/**/kuc1991_controller:\n  ros__parameters:\n    law: norm_optimal\n'
                '    model_error: 0.1\n/**/kuc1991_plant:\n  ros__parameters:\n    t_f: 0.5\n')
    custom = {'experiment.params_resolved': resolved,
              'experiment.overrides': json.dumps({'kuc1991_controller': {'model_error': 0.2}})}
    assert recorded_settings(custom, 'kuc1991_controller') == (
        {'law': 'norm_optimal', 'model_error': 0.2}, 'start-up')
    assert recorded_settings(custom, 'kuc1991_plant') == ({'t_f': 0.5}, 'start-up')
    read = dict(custom, **{'kuc1991_plant.parameters': json.dumps({'t_f': 1.0})})
    assert recorded_settings(read, 'kuc1991_plant') == ({'t_f': 1.0}, 'read back')
    assert recorded_settings({}, 'kuc1991_plant') == ({}, None)
    assert recorded_settings({'experiment.params_resolved': '{[', 'experiment.overrides': '{'},
                             'kuc1991_plant') == ({}, None)


def test_the_law_of_a_bag_without_settings_is_unknown_not_the_default():
    from ilc_ros.bag.joint_space import BagAnalysis
    bare = BagAnalysis(path='x', trials=[], custom_data={}, joint_names=[],
                       controller='kuc1991_controller')
    assert bare.law() == {'law': 'unknown'}
    started = BagAnalysis(path='x', trials=[], joint_names=[], controller='kuc1991_controller',
                          custom_data={'experiment.overrides': json.dumps(
                              {'kuc1991_controller': {'law': 'pd_q', 'pdq_kp': 0.5}})})
    assert started.law() == {'law': 'pd_q', 'pdq_kp': 0.5}


def test_ask_again_ignores_the_late_answer_of_a_call_it_gave_up():
    from ilc_ros.ros.services import AskAgain
    now = [0.0]
    service, answers = Service(lose=5), []
    call = AskAgain(service, timeout=1.0, clock=lambda: now[0])
    assert call.poll(lambda: _request(), answers.append) and call.busy
    now[0] = 0.9
    call.poll(lambda: _request(), answers.append)
    assert len(service.calls) == 1
    now[0] = 1.5
    call.poll(lambda: _request(), answers.append)
    assert service.removed == [service.calls[0]] and len(service.calls) == 2
    assert call.retries == 1
    late = service.calls[0]
    late.set_result('late')                      # answered after it was given up: ignored
    assert answers == [] and call.busy
    service.calls[1].set_result('on time')
    assert answers == [service.calls[1]] and not call.busy


def _request():
    from rcl_interfaces.srv import GetParameters
    return GetParameters.Request(names=['a'])
