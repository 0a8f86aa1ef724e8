"""The operator UI in a real browser (Debian's chromium via Playwright) against a running SITL
swarm of three (issue 6, "Tests"). The switch tests need the starting formation (disarmed
blimps do not move), so they run first; then the blimps are armed and flown. The ground station
is read through /api/state, the simulated blimps through the simulator's ground truth.
"""

from __future__ import annotations

import math
import os
import time

import pytest

from tests.ui.conftest import wait_until

FIG4_TEXT = "blimp 1 cannot see blimp 3: yaw the leader to bring it into view"


def leader_of(swarm) -> int:
    return swarm.state()["leader"]


def tile_frames(page, sysid: int) -> int:
    return int(page.get_attribute(f"#tile-{sysid}", "data-frames") or 0)


def tile_digest(page, sysid: int) -> str:
    """A digest of the pixels the page drew in blimp sysid's tile."""
    return page.evaluate("""(s) => {
        const c = document.querySelector(`#tile-${s} canvas`);
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let h = 0;
        for (let i = 0; i < d.length; i += 7) h = (h * 31 + d[i]) >>> 0;
        return `${c.width}x${c.height}:${h}`;
    }""", sysid)


def switch_to(page, swarm, sysid: int) -> None:
    """Ask for a leader by its hot key and wait until the ground station has switched."""
    page.keyboard.press(f"Digit{swarm.state()['order'].index(sysid) + 1}")
    wait_until(f"blimp {sysid} leading", lambda: leader_of(swarm) == sysid)


def test_page_shows_one_tile_per_blimp_with_changing_frames(swarm, browser_page):
    page = browser_page
    assert page.locator("#tiles .tile").count() == 3
    for s in (1, 2, 3):
        wait_until(f"frames in tile {s}", lambda s=s: tile_frames(page, s) >= 3)
    first = {s: (tile_frames(page, s), tile_digest(page, s)) for s in (1, 2, 3)}
    for s in (1, 2, 3):
        # a live camera: new frames arrive and their pixels differ (sensor noise at least)
        wait_until(f"new frames in tile {s}",
                   lambda s=s: tile_frames(page, s) >= first[s][0] + 3
                   and tile_digest(page, s) != first[s][1])
    assert page.text_content("#leader") == "1"
    assert "LEADER" in page.text_content("#tile-1 .role")


def test_starting_formation_is_what_the_switch_tests_need(swarm):
    # blimps 1 and 2 see each other; blimp 1 does not see blimp 3 (tests/ui/seeds.py)
    def sees(state, o, t):
        return any(d["sysid"] == t for d in swarm.blimp(state, o)["detections"])

    wait_until("1 and 2 seeing each other",
               lambda: (lambda st: sees(st, 1, 2) and sees(st, 2, 1))(swarm.state()))
    for _ in range(10):
        assert not sees(swarm.state(), 1, 3), "blimp 1 sees blimp 3: pick another seed"
        time.sleep(0.1)


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def test_top_view_is_the_layout_in_the_leaders_frame(swarm, browser_page):
    """The blimps start with different headings (scenario random, each gyro from its own zero):
    the top view, drawn from the swarm layout, puts blimp 2 (it and the leader see each other)
    where the room has it relative to the leader, pointing its true way relative to the
    leader's, and holds it still while the blimps are still."""
    def in_leader_frame(state):
        est, truth = state["estimated"].get("2"), state["truth"]
        if not est or not est.get("observable") or not truth:
            return None
        lead, it = truth["1"], truth["2"]
        dn, de = it["n"] - lead["n"], it["e"] - lead["e"]
        c, s = math.cos(lead["yaw"]), math.sin(lead["yaw"])
        want = (dn * c + de * s, -dn * s + de * c, _wrap(it["yaw"] - lead["yaw"]))
        return est, want

    def matches():
        got = in_leader_frame(swarm.state())
        if got is None:
            return None
        est, (x, y, head) = got
        ok = (math.hypot(est["n"] - x, est["e"] - y) < 0.3
              and abs(_wrap(est["yaw"] - head)) < math.radians(10))
        return got if ok else None

    est, want = wait_until("blimp 2 placed by the layout where the room has it", matches, 30)
    time.sleep(1.0)
    later = swarm.state()["estimated"]["2"]
    assert math.hypot(later["n"] - est["n"], later["e"] - est["e"]) < 0.05
    assert abs(_wrap(later["yaw"] - est["yaw"])) < math.radians(2)
    page = browser_page
    wait_until("the page drawing blimp 2 (not listed as unplaced)",
               lambda: "2 (" not in (page.text_content("#unplaced") or ""))


def drawn_layout(page) -> dict[int, tuple[float, float, float]]:
    """{sysid: (n, e [m], yaw [rad])} of the blimps the page's top view last drew (ui.js
    `ui.drawn`: canvas px back to metres in the leader's frame)."""
    drawn = page.evaluate("() => window.blimpUi.drawn || {}")
    return {int(s): ((d["cy"] - d["y"]) / d["scale"], (d["x"] - d["cx"]) / d["scale"], d["yaw"])
            for s, d in drawn.items()}


# The drawn view holds still: each blimp's bearing from the leader to 2 deg, its heading to 3 deg,
# its range to 0.1 m, over 3 s. A view that rotates per blimp is off by the start heading
# differences: in scenario random 339 they are tens of degrees (the test asserts over 20 deg),
# ten times the angle tolerances. The range carries the layout's range noise, which is not a
# rotation: eqs 2-3 err by 3 % (layout.py range_sigma_frac), 0.07 m a sighting at 2.4 m, and
# still blimps were measured to move 15-49 mm in range but under 0.2 deg in bearing and heading
# (the gyros drift some 0.2 deg/s, issue 15: 8-9 deg in 40 s, 0.6 deg over 3 s).
HOLD_BEARING_RAD, HOLD_HEADING_RAD, HOLD_RANGE_M = math.radians(2.0), math.radians(3.0), 0.1


def test_top_view_drawn_on_the_page_holds_still(swarm, browser_page):
    """Blimps started at different headings, nothing moving: the top view the page draws (its
    canvas, in the leader's frame) puts every placed blimp at the same place and heading at three
    moments 1.5 s apart, and the followers where the room has them relative to the leader."""
    page = browser_page
    truth = swarm.truth_latest()
    yaws = [v[5] for _, v in truth.values()]
    spread = max(abs(_wrap(a - b)) for a in yaws for b in yaws)
    assert spread > math.radians(20), "the blimps must start at different headings"
    wait_until("the page drawing blimp 2 placed",
               lambda: 2 in drawn_layout(page) and swarm.state()["estimated"].get(
                   "2", {}).get("observable"), 30)
    moments, still = [], []
    for _ in range(3):
        moments.append(drawn_layout(page))
        still.append({s: v[:2] for s, (_, v) in swarm.truth_latest().items()})
        time.sleep(1.5)
    # nothing moved in the room (so the view has no reason to)
    for s in still[0]:
        assert math.dist(still[0][s], still[-1][s]) < 0.02, s
    first = moments[0]
    assert len(first) >= 2
    worst = [0.0, 0.0, 0.0]           # bearing [rad], heading [rad], range [m]
    for later in moments[1:]:
        assert set(later) == set(first)
        for s, (n, e, yaw) in first.items():
            if s == 1:                 # the leader: at the origin, pointing up, by construction
                assert later[s] == (n, e, yaw) == (0.0, 0.0, 0.0)
                continue
            ln, le, lyaw = later[s]
            worst = [max(worst[0], abs(_wrap(math.atan2(le, ln) - math.atan2(e, n)))),
                     max(worst[1], abs(_wrap(lyaw - yaw))),
                     max(worst[2], abs(math.hypot(ln, le) - math.hypot(n, e)))]
    print(f"top view drawn over {len(moments)} moments: bearing {math.degrees(worst[0]):.2f} deg,"
          f" heading {math.degrees(worst[1]):.2f} deg, range {worst[2] * 1000:.0f} mm; start "
          f"heading spread {math.degrees(spread):.0f} deg")
    assert worst[0] < HOLD_BEARING_RAD and worst[1] < HOLD_HEADING_RAD
    assert worst[2] < HOLD_RANGE_M
    # drawn in the leader's frame, not each blimp's own: blimp 2 where the room has it
    lead, it = truth[1][1], truth[2][1]
    dn, de = it[0] - lead[0], it[1] - lead[1]
    c, s = math.cos(lead[5]), math.sin(lead[5])
    n, e, yaw = first[2]
    assert math.hypot(n - (dn * c + de * s), e - (-dn * s + de * c)) < 0.3
    assert abs(_wrap(yaw - (it[5] - lead[5]))) < math.radians(10)


def test_clicking_a_blimp_makes_it_leader(swarm, browser_page):
    page = browser_page
    assert leader_of(swarm) == 1
    page.click("#tile-2 .cam")
    wait_until("blimp 2 leading in the ground station", lambda: leader_of(swarm) == 2)
    wait_until("the page showing it", lambda: page.text_content("#leader") == "2"
               and "leader" in (page.get_attribute("#tile-2", "class") or ""))
    page.click("#tile-1 .cam")
    wait_until("blimp 1 leading again", lambda: leader_of(swarm) == 1)
    events = page.locator("#events li").all_text_contents()
    assert any("leader 1 -> 2" in e for e in events), events


def test_impossible_switch_shows_the_error_and_a_possible_one_clears_it(swarm, browser_page):
    page = browser_page
    assert leader_of(swarm) == 1
    page.keyboard.press("Digit3")             # blimp 1 cannot see blimp 3
    alert = page.locator('#alerts [data-kind="leader_selection"]')
    alert.wait_for(timeout=20_000)
    assert FIG4_TEXT in alert.text_content()
    state = swarm.state()
    assert state["leader"] == 1 and state["pending"] == 3
    assert [a["text"] for a in state["alerts"] if a["kind"] == "leader_selection"] == [FIG4_TEXT]
    shot = os.environ.get("BLIMP_UI_SCREENSHOT")
    if shot:                                  # docs/ui.png: BLIMP_UI_SCREENSHOT=docs/ui.png
        page.screenshot(path=shot)
    page.keyboard.press("Digit2")             # blimps 1 and 2 see each other
    wait_until("blimp 2 leading", lambda: leader_of(swarm) == 2)
    alert.wait_for(state="detached", timeout=20_000)
    assert not [a for a in swarm.state()["alerts"] if a["kind"] == "leader_selection"]


def test_page_hidden_or_left_is_a_zero_command(swarm, browser_page):
    page = browser_page
    page.keyboard.down("KeyW")
    try:
        wait_until("forward applied", lambda: swarm.state()["command"]["forward"] > 0.5)
        page.evaluate("window.dispatchEvent(new Event('blur'))")   # the operator looks away
        wait_until("zero command", lambda: swarm.state()["command"]["forward"] == 0.0)
        for _ in range(8):                     # and it stays zero while the key is still down
            time.sleep(0.1)
            assert swarm.state()["command"]["forward"] == 0.0
    finally:
        page.keyboard.up("KeyW")


def test_gamepad_sticks_command_the_leader(swarm, browser_page):
    """The Gamepad API path, with the browser's gamepad list replaced by one pad whose sticks
    the test moves (there is no USB pad on a test machine)."""
    page = browser_page
    page.evaluate("""() => {
        window.testPad = {connected: true, id: 'test pad', axes: [0, 0, 0, 0],
                          buttons: Array.from({length: 16}, () => ({pressed: false}))};
        navigator.getGamepads = () => [window.testPad];
    }""")
    try:
        page.evaluate("window.testPad.axes = [0.5, -0.8, 0, -0.6]")   # ahead, right, up
        want = {"forward": 0.8, "yaw": 0.5, "vertical": 0.6}
        wait_until("the pad's sticks applied", lambda: swarm.state()["command"] == want)
        assert page.text_content("#input-source").startswith("gamepad")
        page.evaluate("window.testPad.axes = [0.05, 0, 0, 0]")        # inside the dead zone
        wait_until("zero command", lambda: swarm.state()["command"] == {
            "forward": 0.0, "yaw": 0.0, "vertical": 0.0})
    finally:
        page.evaluate("navigator.getGamepads = () => []")


def test_holding_the_forward_key_moves_the_simulated_leader(swarm, browser_page):
    page = browser_page
    page.click("#arm-all")
    wait_until("every blimp armed", lambda: all(
        b["telemetry"]["armed"] for b in swarm.state()["blimps"]), 30)
    leader = leader_of(swarm)
    t0, v0 = swarm.truth_latest()[leader]
    yaw = v0[5]
    page.keyboard.down("KeyW")
    try:
        wait_until("forward applied to the leader",
                   lambda: swarm.state()["command"]["forward"] == 1.0)
        time.sleep(1.2)
    finally:
        page.keyboard.up("KeyW")
    wait_until("the command back to zero", lambda: swarm.state()["command"]["forward"] == 0.0)
    # ground truth, 1.5 simulated seconds later: the leader moved ahead along its heading
    wait_until("ground truth to advance",
               lambda: swarm.truth_latest()[leader][0] >= t0 + 2_500_000, 30)
    t1, v1 = swarm.truth_latest()[leader]
    ahead = (v1[0] - v0[0]) * math.cos(yaw) + (v1[1] - v0[1]) * math.sin(yaw)
    assert ahead > 0.15, f"blimp {leader} moved {ahead:.3f} m ahead"


def test_emergency_stop_disarms_every_simulated_blimp(swarm, browser_page):
    page = browser_page
    page.click("#arm-all")
    wait_until("every blimp armed", lambda: all(
        b["telemetry"]["armed"] for b in swarm.state()["blimps"]), 30)
    wait_until("some rotor turning (ground truth)", lambda: any(
        max(abs(r) for r in v[12:16]) > 0.02 for _, v in swarm.truth_latest().values()), 30)
    t_stop = max(t for t, _ in swarm.truth_latest().values())
    page.click("#estop")
    wait_until("every blimp reporting disarmed", lambda: not any(
        b["telemetry"]["armed"] for b in swarm.state()["blimps"]), 30)

    def rotors_stopped():
        latest = swarm.truth_latest()
        return len(latest) == 3 and all(
            t > t_stop + 1_000_000 and max(abs(r) for r in v[12:16]) < 0.005
            for t, v in latest.values())

    wait_until("every simulated rotor stopped (ground truth)", rotors_stopped, 30)
    events = page.locator("#events li").all_text_contents()
    assert any("EMERGENCY STOP" in e for e in events)
    assert sum("disarmed" in e for e in events) >= 3, events


def test_websocket_silence_is_a_zero_command(swarm):
    """A browser that stops talking (frozen tab, dead Wi-Fi) stops commanding: the ground station
    zeroes the sticks once nothing came for 0.5 s, while the socket stays open."""
    import asyncio
    import concurrent.futures

    import aiohttp

    async def go():
        async with aiohttp.ClientSession() as http:
            async with http.ws_connect(swarm.url.rstrip("/") + "/ws") as ws:
                applied = False
                for _ in range(100):              # talk until the yaw is seen applied
                    await ws.send_json({"type": "sticks", "forward": 0.0, "vertical": 0.0,
                                        "yaw": 0.7})
                    state = await asyncio.to_thread(swarm.state)
                    if state["command"]["yaw"] == 0.7:
                        applied = True
                        break
                    await asyncio.sleep(0.1)
                assert applied, "the ground station never applied the yaw"
                # then silence
                await asyncio.to_thread(wait_until, "zero yaw after silence",
                                        lambda: swarm.state()["command"]["yaw"] == 0.0)
                assert not ws.closed

    # in a thread of its own: Playwright's sync API holds this thread's event loop
    with concurrent.futures.ThreadPoolExecutor(1) as pool:
        pool.submit(asyncio.run, go()).result()


def test_truth_view_draws_the_room_the_truth_file_gives(swarm, browser_page):
    """The simulator writes its room into the truth CSV (`# room_m=`); the page's truth view
    scales to it: the run's lab (12 m x 8 m) live, and a 30 m x 20 m hall drawn by the page's
    own drawTruth, each blimp where the room has it (canvas px back to metres)."""
    page = browser_page
    state = wait_until("a state with the room", lambda: (s := swarm.state()).get("truth_room")
                       and s.get("truth") and s)
    assert state["truth_room"] == {"n": 12.0, "e": 8.0}
    got = wait_until("the page drawing the truth view", lambda: page.evaluate(
        "() => window.blimpUi.drawnTruth && window.blimpUi.drawnTruth.px[1] ? "
        "window.blimpUi.drawnTruth : null"))
    assert got["room"] == {"n": 12, "e": 8}
    hall = page.evaluate("""() => {
        const s = JSON.parse(JSON.stringify(window.blimpUi.state));
        s.truth_room = { n: 30, e: 20 };
        s.truth = { "1": { n: 25, e: 18, h: 1, yaw: 0, t_s: 0 } };
        drawTruth(s);
        const c = document.getElementById("view-truth");
        return { px: window.blimpUi.drawnTruth.px[1], w: c.width, h: c.height };
    }""")
    w, h = hall["w"], hall["h"]
    scale = min((w - 10) / 20, (h - 10) / 30)
    ox, oy = (w - 20 * scale) / 2, (h - 30 * scale) / 2
    e, n = (hall["px"]["x"] - ox) / scale, 30 - (hall["px"]["y"] - oy) / scale
    assert (n, e) == (pytest.approx(25.0), pytest.approx(18.0))
    assert 0 <= hall["px"]["x"] <= w and 0 <= hall["px"]["y"] <= h
