/* Mixer with saturation by priority: the wrench components are added one by one, vertical force,
 * pitch torque, yaw torque, forward force, each scaled by the largest factor in [0, 1] that keeps
 * every rotor within its limits given what is already committed. See mixer.h. */
#include "mixer.h"

#include <math.h>
#include <string.h>

static const mixer_axis_t PRIORITY[MIXER_WRENCH_COUNT] = {MIXER_FZ, MIXER_PITCH, MIXER_YAW,
                                                          MIXER_FX};

static float clampf(float v, float lo, float hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

void mixer_apply(const mixer_params_t *p, const float wrench[MIXER_WRENCH_COUNT],
                 float cmd[HAL_ROTOR_COUNT], mixer_status_t *status)
{
    mixer_status_t st;
    memset(&st, 0, sizeof(st));
    float lo[HAL_ROTOR_COUNT], hi[HAL_ROTOR_COUNT];
    for (int r = 0; r < HAL_ROTOR_COUNT; r++) {
        cmd[r] = 0.0f;
        lo[r] = isfinite(p->out_min[r]) ? clampf(p->out_min[r], -1.0f, 0.0f) : 0.0f;
        hi[r] = isfinite(p->out_max[r]) ? clampf(p->out_max[r], 0.0f, 1.0f) : 0.0f;
    }
    for (int k = 0; k < MIXER_WRENCH_COUNT; k++) {
        const int j = (int)PRIORITY[k];
        const uint8_t bit = (uint8_t)(1u << j);
        float u = wrench[j];
        if (!isfinite(u)) {
            st.nonfinite |= bit;
            u = 0.0f;
        }
        float d[HAL_ROTOR_COUNT];
        float scale = 1.0f;
        for (int r = 0; r < HAL_ROTOR_COUNT; r++) {
            d[r] = p->m[r][j] * u;
            if (!isfinite(d[r])) {
                d[r] = 0.0f;
                scale = 0.0f;
                st.nonfinite |= bit;
            } else if (d[r] > 0.0f && cmd[r] + d[r] > hi[r]) {
                scale = fminf(scale, (hi[r] - cmd[r]) / d[r]);
            } else if (d[r] < 0.0f && cmd[r] + d[r] < lo[r]) {
                scale = fminf(scale, (lo[r] - cmd[r]) / d[r]);
            }
        }
        scale = clampf(scale, 0.0f, 1.0f);
        if (scale < 1.0f && u != 0.0f) {
            st.saturated |= bit;
        }
        for (int r = 0; r < HAL_ROTOR_COUNT; r++) {
            /* The clamp only absorbs rounding: scale already keeps cmd within [lo, hi]. */
            cmd[r] = clampf(cmd[r] + scale * d[r], lo[r], hi[r]);
        }
        st.scale[j] = scale;
        st.delivered[j] = scale * u;
    }
    if (status != NULL) {
        *status = st;
    }
}

void mixer_geometry_default(mixer_geometry_t *g)
{
    g->yaw_arm_m = 0.15f;
    g->pitch_arm_front_m = 0.25f;
    g->pitch_arm_rear_m = 0.25f;
    g->horiz_z_m = 0.0f;
    g->max_thrust_n = 0.06f;
}

/* Effectiveness (thrusts T in N, vertical thrust up positive):
 *   Fx = TL + TR, Fz = -(TF + TB), yaw = d (TL - TR), pitch = h (TL + TR) + aF TF - aB TB.
 * Inverse: TL,R = Fx/2 +- yaw/(2d); TF = (-aB Fz + pitch - h Fx)/(aF + aB),
 * TB = (-aF Fz - pitch + h Fx)/(aF + aB); then divided by the max thrust. */
int mixer_params_from_geometry(mixer_params_t *p, const mixer_geometry_t *g)
{
    const float d = g->yaw_arm_m, af = g->pitch_arm_front_m, ab = g->pitch_arm_rear_m;
    const float tm = g->max_thrust_n, h = g->horiz_z_m;
    if (!(d > 0.0f) || !(af > 0.0f) || !(ab > 0.0f) || !(tm > 0.0f) || !isfinite(h) ||
        !isfinite(d) || !isfinite(af) || !isfinite(ab) || !isfinite(tm)) {
        return -1;
    }
    const float s = 1.0f / (af + ab);
    const float m[HAL_ROTOR_COUNT][MIXER_WRENCH_COUNT] = {
        /*            Fx          Fz      yaw             pitch */
        [MIXER_ROTOR_LEFT] = {0.5f, 0.0f, 0.5f / d, 0.0f},
        [MIXER_ROTOR_RIGHT] = {0.5f, 0.0f, -0.5f / d, 0.0f},
        [MIXER_ROTOR_FRONT] = {-h * s, -ab * s, 0.0f, s},
        [MIXER_ROTOR_REAR] = {h * s, -af * s, 0.0f, -s},
    };
    for (int r = 0; r < HAL_ROTOR_COUNT; r++) {
        for (int j = 0; j < MIXER_WRENCH_COUNT; j++) {
            p->m[r][j] = m[r][j] / tm;
        }
        p->out_min[r] = -1.0f;
        p->out_max[r] = 1.0f;
    }
    return 0;
}

void mixer_params_default(mixer_params_t *p)
{
    mixer_geometry_t g;
    mixer_geometry_default(&g);
    (void)mixer_params_from_geometry(p, &g);
}

size_t mixer_sizeof_params(void) { return sizeof(mixer_params_t); }
size_t mixer_sizeof_status(void) { return sizeof(mixer_status_t); }
size_t mixer_sizeof_geometry(void) { return sizeof(mixer_geometry_t); }
