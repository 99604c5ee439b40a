"""
The simulated boards against a client that behaves as qbrobotics' qbAPI v6 (issue 13).

The client (test/support/qbapi_client.py) is written from qbmove-protocol.md §12 and §3.9, not
from the project's driver: drain before every write, 4 ms of busy-polling for the header and
4 ms for the rest, text replies read through the 200 ms / 50 ms window, GET_ACTIVATE 1 ms after
ACTIVATE.  The boards run in a child process, as vsa_sim runs apart from qbadmin.
"""

import time

import pytest
from qbapi_client import QbApiClient
from sim_process import bus_process, minimal_responder
from vsa_test_support import wait_for

from vsa_ros.core import qbmove_protocol as qp


def board(device_id, **extra):
    return dict(device_id=device_id, watchdog_period=0, seed=device_id, **extra)


def retry(call, attempts=10):
    # As the ROS handler's max_repeats (§3.9) and API7's scan passes, retried: a machine
    # shared with other loads can delay a few replies in a row past 4 ms (the minimal
    # responder's too).  The late replies are counted by the client and checked in the
    # timing test below, against what the same machine does to a minimal responder.
    for _ in range(attempts):
        value = call()
        if value is not None:
            return value
        time.sleep(0.005)   # paced like qbAPI's retries, not a wait for a condition
    return None


@pytest.fixture(scope='module')
def one_board():
    with bus_process([[board(1)]]) as peer:
        yield peer


def test_ping_and_polling_ids_1_to_127_at_both_speeds(one_board):
    with QbApiClient(one_board.paths[0]) as client:
        assert retry(lambda: client.ping(1) or None) and not client.ping(2)
        assert client.list_devices(passes=2) == [1]
    # qbadmin -P at 460800: a 2 Mbaud board stays silent (its UART sees framing errors).
    with QbApiClient(one_board.paths[0], baudrate=460_800) as client:
        assert client.list_devices() == []


def test_info_by_command_and_by_question_mark(one_board):
    with QbApiClient(one_board.paths[0]) as client:
        info = qp.parse_info(client.get_info(1))
        assert info.device_id == 1 and info.firmware_version == 'QBADV v6.1.2'
        assert info.max_stiffness == 3000 and info.motor_enabled is False
        # qbadmin's ping without ID: the unframed ?\r\n, one board only.
        assert qp.parse_info(client.info_all()).device_id == 1


def test_parameter_list_through_the_text_window(one_board):
    with QbApiClient(one_board.paths[0]) as client:
        raw = client.get_param_list(1)
        assert len(raw) == 4 + 1151                 # the QBADV list, read until silence
        params = qp.decode_param_list(raw)
        assert params.num_params == 13
        assert params.entries[qp.Param.ID].values == (1,)
        assert params.entries[qp.Param.CURRENT_LIMIT].values == (1500,)
        # A text read leaves nothing behind for the next framed request.
        assert retry(lambda: client.get_activate(1)) == 0x00


def test_activation_inputs_measurements_and_currents(one_board):
    with QbApiClient(one_board.paths[0]) as client:
        assert retry(lambda: client.activate(1, True)) == 0x03
        client.set_inputs(1, 2000, -1000)

        def arrived():                      # 0.4 rad at 6 rad/s, then the servo's lag
            reading = retry(lambda: client.get_measurements(1))
            return reading is not None and abs(reading[0] - 2000) <= 8 \
                and abs(reading[1] + 1000) <= 8 and abs(reading[2] - 500) <= 60
        assert wait_for(arrived, timeout=5.0)
        # GET_INPUTS is not negated on FW-ADV (§3.5): it reads back with the opposite sign.
        assert retry(lambda: client.get_inputs(1)) == (-2000, 1000)
        m1, m2, shaft = retry(lambda: client.get_measurements(1))
        assert abs(m1 - 2000) <= 8 and abs(m2 + 1000) <= 8 and abs(shaft - 500) <= 60
        c1, c2 = retry(lambda: client.get_currents(1))
        assert c1 > 0 > c2 and abs(c1) < 7729
        assert retry(lambda: client.activate(1, False)) == 0x00
        client.set_inputs(1, 0, 0)


def test_watchdog_switches_the_activation_off_after_silence(one_board):
    with QbApiClient(one_board.paths[0]) as client:
        assert retry(lambda: client.activate(1, True)) == 0x03
        client.set_watchdog(1, 40)          # qbadmin -W 40: 0.4 s [I: §3.7 tick length]
        time.sleep(0.1)                     # silent for a quarter of the period: still on
        assert retry(lambda: client.get_activate(1)) == 0x03
        time.sleep(0.8)                     # no byte for twice the period: the behaviour
        assert retry(lambda: client.get_activate(1)) == 0x00
        client.set_watchdog(1, 0)
        client.activate(1, False)


def test_four_boards_answer_each_command_and_only_their_own_ids():
    with bus_process([[board(i) for i in (1, 2, 3, 4)]]) as peer:
        with QbApiClient(peer.paths[0]) as client:
            assert client.list_devices(passes=2) == [1, 2, 3, 4]
            for i in (1, 2, 3, 4):
                assert qp.parse_info(client.get_info(i)).device_id == i
                assert retry(lambda: client.activate(i, True)) == 0x03
                client.set_inputs(i, 100 * i, -100 * i)

            def arrived(i):
                reading = retry(lambda: client.get_measurements(i))
                return reading is not None and abs(reading[0] - 100 * i) <= 8 \
                    and abs(reading[1] + 100 * i) <= 8
            assert wait_for(lambda: all(arrived(i) for i in (1, 2, 3, 4)), timeout=5.0)
            for i in (1, 2, 3, 4):
                m1, m2, _ = retry(lambda: client.get_measurements(i))
                assert abs(m1 - 100 * i) <= 8 and abs(m2 + 100 * i) <= 8
                assert qp.decode_param_list(client.get_param_list(i)).device_id == i
        with QbApiClient(peer.paths[0], baudrate=460_800) as client:
            assert client.list_devices() == []
        stats = peer.stats()
        assert stats['ports'][0]['collisions'] == 0 and stats['ports'][0]['errors'] == 0


def late_replies(paths, requests, block=20):
    # The peers in turn, in blocks, so both see the same load from the rest of the machine:
    # short ones, as a burst of other work lasts a few hundred requests.
    clients = [QbApiClient(path) for path in paths]
    try:
        for start in range(0, requests, block):
            for client in clients:
                for k in range(start, min(requests, start + block)):
                    client.get_measurements(1 + k % 4)
        assert all(client.requests == requests for client in clients)
        return [client.late + client.bad for client in clients]
    finally:
        for client in clients:
            client.close()


# Alone, after the parallel run: a latency comparison is only fair when no other test shares
# the two cores (in parallel CI it saw 101 late replies against the responder's 7).
@pytest.mark.exclusive
def test_late_replies_at_maximum_co_contraction_are_as_rare_as_a_minimal_responders():
    # Four boards with motor references +-2.876 rad (the clamp of qbadmin -s 20000,-20000):
    # before issue 13, 7 % of the replies missed qbAPI's 4 ms (late, or a late one read as the
    # next) against 0.3 % for a minimal pty responder on the same loaded machine.  Both peers
    # serve 2000 requests here, in turn; the simulator may not be late much more often than
    # the machine makes the minimal responder (10 000 requests: bench/sim_latency.py).
    requests = 2000
    with bus_process([[board(i) for i in (1, 2, 3, 4)]]) as peer, \
            minimal_responder() as responder:
        with QbApiClient(peer.paths[0]) as client:
            for i in (1, 2, 3, 4):
                retry(lambda: client.activate(i, True))
                client.set_inputs(i, 15000, -15000)
        time.sleep(1.0)                     # the motors travel out to their stops
        simulated, baseline = late_replies([peer.paths[0], responder.paths[0]], requests)
        stats = peer.stats()
    print(f'late or bad replies in {requests}: simulator {simulated}, minimal responder '
          f'{baseline}; physics skipped {stats["skipped_cycles"]} cycles, max lag '
          f'{stats["max_lag"] * 1e3:.1f} ms; reader over 1 ms {stats["ports"][0]["slow_serves"]} '
          f'times, longest {stats["ports"][0]["max_serve_time"] * 1e3:.1f} ms')
    # Generous: on a machine shared with other loads a Python peer with more to do per
    # request (and a second thread) loses more replies to preemption than the minimal one.
    assert simulated <= 3 * baseline + 0.03 * requests
