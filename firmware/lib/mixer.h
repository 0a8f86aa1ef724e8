/* Mixer: wrench [forward force, vertical force, yaw torque, pitch torque] -> 4 rotor commands in
 * [-1, 1] through a 4x4 matrix (cmd = M * wrench, M already divided by each rotor's max thrust),
 * with per-rotor output limits. Saturation by priority (DESIGN.md "mixer"): vertical force
 * (height) first, then pitch torque (swing damping), then yaw torque, then forward force. Each
 * component is added in that order, scaled down (by one factor in [0, 1], never wrapped or
 * clipped per rotor) only as far as needed to keep every rotor within limits, so a lower-priority
 * component never changes what a higher-priority one delivers. NaN/Inf components are zeroed.
 *
 * Default airframe (0.8 m envelope, the rotors on the gondola), body FRD about the centre of
 * gravity:
 *   left, right: horizontal, thrust along +x, at y = -/+ 0.15 m (arm for yaw), z = 0
 *   front, rear: vertical, positive command = thrust UP (-z), at x = +/- 0.25 m (arm for pitch)
 *   max thrust 0.06 N per rotor, both directions (reversible propellers)
 * so forward force <= 0.12 N, vertical force <= 0.12 N, yaw torque <= 0.018 N.m, pitch torque
 * <= 0.03 N.m (each alone). Signs: yaw torque positive nose right, pitch positive nose up. */
#pragma once
#include <stddef.h>
#include <stdint.h>

#include "hal/rotors.h"

#define MIXER_WRENCH_COUNT 4

/* Wrench components (columns of M). */
typedef enum {
    MIXER_FX = 0,    /* [N] forward force, body x */
    MIXER_FZ = 1,    /* [N] vertical force, body z, DOWN positive */
    MIXER_YAW = 2,   /* [N.m] yaw torque, body z, positive nose right */
    MIXER_PITCH = 3, /* [N.m] pitch torque, body y, positive nose up */
} mixer_axis_t;

/* Rotors (rows of M), the HAL order. */
typedef enum {
    MIXER_ROTOR_LEFT = 0,
    MIXER_ROTOR_RIGHT = 1,
    MIXER_ROTOR_FRONT = 2,
    MIXER_ROTOR_REAR = 3,
} mixer_rotor_t;

typedef struct {
    float m[HAL_ROTOR_COUNT][MIXER_WRENCH_COUNT]; /* [1/N, 1/(N.m)] rotor cmd = m * wrench */
    float out_min[HAL_ROTOR_COUNT]; /* [-] lower limit per rotor, in [-1, 0] */
    float out_max[HAL_ROTOR_COUNT]; /* [-] upper limit per rotor, in [0, 1] */
} mixer_params_t;

/* Bit per wrench component: 1u << MIXER_FX etc. */
typedef struct {
    float scale[MIXER_WRENCH_COUNT];     /* [-] fraction of each component delivered, in [0, 1] */
    float delivered[MIXER_WRENCH_COUNT]; /* [N, N.m] wrench actually commanded = scale * input */
    uint8_t saturated;                   /* components scaled down (scale < 1) */
    uint8_t nonfinite;                   /* components that were NaN/Inf and were zeroed */
} mixer_status_t;

/* Stateless: wrench[4] (mixer_axis_t order) -> cmd[HAL_ROTOR_COUNT]. Limits are forced into
 * [-1, 0] / [0, 1] (0 must be reachable so that the priority scaling always has a solution).
 * status may be NULL. Every cmd is finite and within limits. */
void mixer_apply(const mixer_params_t *p, const float wrench[MIXER_WRENCH_COUNT],
                 float cmd[HAL_ROTOR_COUNT], mixer_status_t *status);

/* Airframe geometry for building M. */
typedef struct {
    float yaw_arm_m;        /* [m] |y| of each horizontal rotor */
    float pitch_arm_front_m;/* [m] x of the front vertical rotor (> 0) */
    float pitch_arm_rear_m; /* [m] |x| of the rear vertical rotor (> 0) */
    float horiz_z_m;        /* [m] z of the horizontal rotors below the CG (> 0 below): forward
                               force then also pitches nose up, which M compensates */
    float max_thrust_n;     /* [N] max thrust of each rotor (same for all) */
} mixer_geometry_t;

/* The default airframe above. */
void mixer_geometry_default(mixer_geometry_t *g);
/* M from a geometry (exact inverse of its effectiveness matrix), limits [-1, 1]. Returns 0 on
 * success, -1 when the geometry is degenerate (non-positive arm or thrust): p untouched. */
int mixer_params_from_geometry(mixer_params_t *p, const mixer_geometry_t *g);
/* mixer_params_from_geometry(p, default geometry) (= firmware/params.toml MIX_*). */
void mixer_params_default(mixer_params_t *p);

/* Layout guards for the ctypes mirrors in tests. */
size_t mixer_sizeof_params(void);
size_t mixer_sizeof_status(void);
size_t mixer_sizeof_geometry(void);
