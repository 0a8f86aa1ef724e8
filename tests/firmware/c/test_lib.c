/* Plain C check of firmware/lib without Python, built with -fsanitize=address,undefined by
 * tests/firmware/test_lib_c.py: each algorithm on one representative scenario plus hostile input
 * (NaN, Inf, zero dt), asserting the results and that nothing non-finite ever comes out. */
#undef NDEBUG
#include <assert.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#include "lib/alt_kf.h"
#include "lib/att_filter.h"
#include "lib/mixer.h"
#include "lib/pid.h"
#include "lib/swing.h"

#define DT 0.01f

static void test_att_filter(void)
{
    const att_filter_params_t p = {.kp = 1.0f, .ki = 0.05f, .acc_tol_m_s2 = 1.0f,
                                   .bias_max_rad_s = 0.1f, .acc_timeout_s = 1.0f};
    att_filter_state_t s;
    att_filter_reset(&s);
    /* Still, nose up 0.2 rad, gyro biased; starts from a wrong guess. */
    const float pitch = 0.2f;
    att_filter_input_t in = {.gyro_rad_s = {0.01f, -0.02f, 0.0f},
                             .accel_m_s2 = {ATT_GRAVITY_M_S2 * sinf(pitch), 0.0f,
                                            -ATT_GRAVITY_M_S2 * cosf(pitch)}};
    att_filter_init(&s, 0.3f, -0.1f, 0.0f);
    for (int k = 0; k < 12000; k++) {
        assert(att_filter_update(&s, &p, &in, DT));
    }
    assert(fabsf(s.pitch_rad - pitch) < 3e-3f);
    assert(fabsf(s.roll_rad) < 3e-3f);
    assert(att_filter_health(&s, &p) == ATT_FILTER_HEALTH_OK);
    assert(fabsf(att_filter_accel_up_m_s2(&s, in.accel_m_s2)) < 0.05f);
    /* Hostile input: refused, outputs stay finite. */
    in.gyro_rad_s[1] = NAN;
    assert(!att_filter_update(&s, &p, &in, DT));
    in.gyro_rad_s[1] = 0.0f;
    assert(!att_filter_update(&s, &p, &in, 0.0f));
    assert(!att_filter_update(&s, &p, &in, INFINITY));
    assert(isfinite(s.roll_rad) && isfinite(s.pitch_rad) && isfinite(s.yaw_rad));
    assert(s.rejected_inputs == 3u);
}

static void test_alt_kf(void)
{
    const alt_kf_params_t p = {.range_min_m = 0.04f, .range_max_m = 4.0f, .tilt_max_rad = 0.6f,
                               .range_noise_m = 0.02f, .acc_noise = 0.15f, .bias_noise = 0.01f,
                               .bias_max_m_s2 = 1.0f, .gate_sigma = 4.0f, .timeout_s = 0.5f,
                               .reject_reset_s = 1.5f, .stuck_time_s = 1.0f,
                               .stuck_move_m = 0.1f, .stuck_eps_m = 0.0005f};
    alt_kf_state_t s;
    alt_kf_reset(&s);
    assert(alt_kf_health(&s, &p) == 0u);
    /* Climbing at 0.05 m/s, accel bias 0.2, rolled 0.2 rad. */
    const float roll = 0.2f;
    float h = 1.0f;
    for (int k = 1; k <= 3000; k++) {
        h += 0.05f * DT;
        alt_kf_input_t in = {.accel_up_m_s2 = 0.2f, .has_range = (k % 2) == 0,
                             .range = {.range_m = h / cosf(roll), .roll_rad = roll, .valid = true}};
        alt_kf_result_t r = alt_kf_update(&s, &p, &in, DT);
        assert(r == ALT_KF_ACCEPTED || (k == 2 && r == ALT_KF_INITIALISED));
    }
    assert(fabsf(s.x[0] - h) < 0.01f);
    assert(fabsf(s.x[1] - 0.05f) < 0.02f);
    assert(fabsf(s.x[2] - 0.2f) < 0.05f);
    assert(alt_kf_health(&s, &p) == ALT_KF_HEALTH_HEIGHT_OK);
    /* A spike is rejected and counted; garbage is out of range. */
    const alt_kf_range_t spike = {.range_m = h + 1.0f, .valid = true};
    assert(alt_kf_update_range(&s, &p, &spike) == ALT_KF_REJECTED);
    assert(s.rejected == 1u);
    assert(alt_kf_health(&s, &p) & ALT_KF_HEALTH_REJECTED);
    const alt_kf_range_t garbage[] = {{.range_m = NAN, .valid = true},
                                      {.range_m = INFINITY, .valid = true},
                                      {.range_m = 1.0f, .roll_rad = NAN, .valid = true},
                                      {.range_m = 1.0f, .valid = false}};
    for (size_t i = 0; i < sizeof(garbage) / sizeof(garbage[0]); i++) {
        assert(alt_kf_update_range(&s, &p, &garbage[i]) == ALT_KF_OUT_OF_RANGE);
    }
    assert(s.out_of_range == 4u);
    assert(!alt_kf_predict(&s, &p, NAN, DT));
    assert(!alt_kf_predict(&s, &p, 0.0f, -1.0f));
    /* A long dropout: the covariance grows but stays finite and health reports it. */
    for (int k = 0; k < 100000; k++) {
        assert(alt_kf_predict(&s, &p, 0.2f, DT));
    }
    for (int i = 0; i < 3; i++) {
        assert(isfinite(s.x[i]));
        for (int j = 0; j < 3; j++) {
            assert(isfinite(s.P[i][j]));
        }
    }
    assert(!(alt_kf_health(&s, &p) & ALT_KF_HEALTH_HEIGHT_OK));
}

static void test_pid(void)
{
    pid_params_t p;
    pid_params_height_default(&p);
    pid_state_t s;
    pid_reset(&s);
    pid_input_t in = {.setpoint = 10.0f, .measurement = 0.0f, .has_rate = true};
    float out = 0.0f;
    for (int k = 0; k < 1000; k++) {
        out = pid_update(&s, &p, &in, DT);
    }
    assert(out == p.out_max);
    assert(fabsf(s.integral) <= p.i_max);
    in.setpoint = NAN;
    assert(pid_update(&s, &p, &in, DT) == 0.0f);
}

static void test_swing(void)
{
    swing_params_t p;
    swing_params_default(&p);
    swing_state_t s;
    swing_reset(&s);
    /* Pendulum I th'' = -k sin(th) + tau: the reducer takes most of the swing out in 10 s. */
    const float k_nm = 0.054f, inertia = 0.008f;
    float th = 0.3f, w = 0.0f, peak_late = 0.0f;
    for (int n = 0; n < 1500; n++) {
        const swing_input_t in = {.pitch_rate_rad_s = w};
        const float tau = swing_update(&s, &p, &in, DT);
        assert(fabsf(tau) <= p.pitch_max_nm);
        for (int sub = 0; sub < 10; sub++) {
            w += (-k_nm * sinf(th) + tau) / inertia * (DT / 10.0f);
            th += w * (DT / 10.0f);
        }
        if (n >= 1000 && fabsf(th) > peak_late) {
            peak_late = fabsf(th);
        }
    }
    assert(peak_late < 0.02f);
    const swing_input_t bad = {.pitch_rate_rad_s = NAN};
    assert(swing_update(&s, &p, &bad, DT) == 0.0f);
}

static void test_mixer(void)
{
    mixer_params_t p;
    mixer_params_default(&p);
    float cmd[HAL_ROTOR_COUNT];
    mixer_status_t st;
    /* Huge forward force and yaw: vertical force and pitch torque delivered in full. */
    const float w[MIXER_WRENCH_COUNT] = {[MIXER_FX] = 10.0f, [MIXER_FZ] = -0.08f,
                                         [MIXER_YAW] = 0.01f, [MIXER_PITCH] = 0.01f};
    mixer_apply(&p, w, cmd, &st);
    assert(st.scale[MIXER_FZ] == 1.0f && st.scale[MIXER_PITCH] == 1.0f);
    assert(st.scale[MIXER_YAW] == 1.0f && st.scale[MIXER_FX] < 1.0f);
    assert(st.saturated == (1u << MIXER_FX));
    for (int r = 0; r < HAL_ROTOR_COUNT; r++) {
        assert(cmd[r] >= -1.0f && cmd[r] <= 1.0f);
    }
    /* Garbage in: every rotor finite and zero. */
    const float nan_w[MIXER_WRENCH_COUNT] = {NAN, INFINITY, -INFINITY, NAN};
    mixer_apply(&p, nan_w, cmd, NULL);
    for (int r = 0; r < HAL_ROTOR_COUNT; r++) {
        assert(cmd[r] == 0.0f);
    }
    mixer_geometry_t g;
    mixer_geometry_default(&g);
    g.yaw_arm_m = 0.0f;
    assert(mixer_params_from_geometry(&p, &g) == -1);
}

int main(void)
{
    test_att_filter();
    test_alt_kf();
    test_pid();
    test_swing();
    test_mixer();
    puts("test_lib: ok");
    return 0;
}
