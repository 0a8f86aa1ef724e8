/* Altitude Kalman filter: state [height_m (up), climb_rate_m_s (up), accel_bias_m_s2].
 * Predict with the vertical acceleration (specific force rotated to NED, gravity removed, up
 * positive: att_filter_accel_up_m_s2) minus the bias; update with the laser range corrected for
 * tilt, height = range * cos(roll) * cos(pitch) (paper, "laser altimeter"; DESIGN.md "estimate").
 * One Kalman core (predict + one scalar update with an innovation gate) and one measurement model
 * (the tilted range), per STYLE.md. Rides through dropouts (covariance grows), ignores
 * out-of-range readings, counts gate rejections, flags a stuck sensor (and then falls back on the
 * accelerometer-only track since the value froze); health bits = BLIMP_ESTIMATOR_*. */
#pragma once
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* Health bits; equal to the BLIMP_ESTIMATOR_HEALTH entries of mavlink_dialect/blimp.xml. */
#define ALT_KF_HEALTH_HEIGHT_OK 0x02u     /* BLIMP_ESTIMATOR_HEIGHT_OK */
#define ALT_KF_HEALTH_OUT_OF_RANGE 0x04u  /* BLIMP_ESTIMATOR_ALTIMETER_OUT_OF_RANGE */
#define ALT_KF_HEALTH_REJECTED 0x08u      /* BLIMP_ESTIMATOR_ALTIMETER_REJECTED */
#define ALT_KF_HEALTH_STUCK 0x10u         /* BLIMP_ESTIMATOR_ALTIMETER_STUCK */

typedef struct {
    float range_min_m;       /* [m] readings below this are out of range (ignored) */
    float range_max_m;       /* [m] readings above this are out of range (ignored) */
    float tilt_max_rad;      /* [rad] readings while tilted more than this are out of range */
    float range_noise_m;     /* [m] 1-sigma range noise (measurement noise R = this^2) */
    float acc_noise;         /* [m/s^2/sqrt(Hz)] vertical accel noise density (process) */
    float bias_noise;        /* [m/s^3/sqrt(Hz)] accel-bias random walk density (process) */
    float bias_max_m_s2;     /* [m/s^2] clamp of the bias estimate */
    float gate_sigma;        /* innovation gate: reject when |innovation| > gate * sqrt(S) */
    float timeout_s;         /* [s] HEIGHT_OK only if a reading was accepted within this time */
    float reject_reset_s;    /* [s] readings rejected this long in a row: re-initialise on them */
    float stuck_time_s;      /* [s] same range this long ... */
    float stuck_move_m;      /* [m] ... while the accelerometer integrates this much motion: stuck */
    float stuck_eps_m;       /* [m] two ranges closer than this count as the same value */
} alt_kf_params_t;

/* One altimeter reading with the attitude at that time (roll/pitch from att_filter). */
typedef struct {
    float range_m;     /* [m] along body +z */
    float roll_rad;    /* [rad] */
    float pitch_rad;   /* [rad] */
    bool valid;        /* the sensor's own validity flag (false = no target / out of range) */
} alt_kf_range_t;

/* What happened to a reading. */
typedef enum {
    ALT_KF_ACCEPTED = 0,     /* fused */
    ALT_KF_INITIALISED = 1,  /* first reading (or re-initialisation after rejections): state set */
    ALT_KF_OUT_OF_RANGE = 2, /* invalid flag, non-finite, outside [min, max] or too tilted */
    ALT_KF_REJECTED = 3,     /* failed the innovation gate */
    ALT_KF_STUCK = 4,        /* sensor flagged as stuck: not fused */
} alt_kf_result_t;

typedef struct {
    float x[3];              /* height_m (up), climb_rate_m_s (up), accel_bias_m_s2 */
    float P[3][3];           /* covariance, symmetric */
    float since_accept_s;    /* [s] time since the last accepted reading (accumulated dt) */
    float rejected_run_s;    /* [s] time since the first of the current run of rejections */
    float last_range_m;      /* [m] previous in-range raw reading (stuck detector) */
    float same_range_s;      /* [s] how long the raw range has stayed within stuck_eps_m */
    float stuck_vel_m_s;     /* [m/s] accel-only velocity integrated over the same-range run */
    float stuck_disp_m;      /* [m] accel-only displacement integrated over the same-range run */
    float stuck_bias_m_s2;   /* [m/s^2] bias frozen at the start of the same-range run */
    float stuck_h0_m;        /* [m] height estimate at the start of the same-range run */
    float innovation_m;      /* [m] last innovation (measured height - predicted) */
    float meas_height_m;     /* [m] last tilt-corrected height reading (any result) */
    uint32_t accepted;       /* readings fused (saturates, like every counter here) */
    uint32_t rejected;       /* readings refused by the innovation gate */
    uint32_t out_of_range;   /* readings ignored as out of range */
    uint32_t stuck_count;    /* readings ignored because the sensor is stuck */
    uint32_t resets;         /* re-initialisations after a long run of rejections */
    uint32_t rejected_inputs;/* predicts refused: non-finite input or bad dt */
    bool initialised;        /* a reading has set the state */
    bool last_out_of_range;  /* latest reading was out of range (cleared by an in-range one) */
    bool last_rejected;      /* latest in-range reading failed the gate (cleared when accepted) */
    bool stuck;              /* stuck detector raised (cleared when the range changes) */
    bool has_last_range;     /* last_range_m holds a reading */
} alt_kf_state_t;

/* Forget everything: not initialised; the next good reading sets height, zero climb rate. */
void alt_kf_reset(alt_kf_state_t *s);

/* Kalman predict over dt_s with the vertical acceleration (up positive, gravity removed). Before
 * the first reading only the timers run. Returns false (state unchanged) for NaN/Inf input or
 * dt_s not in (0, 1]. */
bool alt_kf_predict(alt_kf_state_t *s, const alt_kf_params_t *p, float accel_up_m_s2, float dt_s);

/* Fuse one altimeter reading (call after the predict of the same step). */
alt_kf_result_t alt_kf_update_range(alt_kf_state_t *s, const alt_kf_params_t *p,
                                    const alt_kf_range_t *in);

/* Input of one whole step. */
typedef struct {
    float accel_up_m_s2;     /* [m/s^2] up positive, gravity removed */
    bool has_range;          /* a new reading arrived this step */
    alt_kf_range_t range;    /* the reading (used when has_range) */
} alt_kf_input_t;

/* The whole step: predict over dt_s, then fuse in->range when in->has_range. Returns the
 * reading's result, or ALT_KF_ACCEPTED when there was no reading. */
alt_kf_result_t alt_kf_update(alt_kf_state_t *s, const alt_kf_params_t *p,
                              const alt_kf_input_t *in, float dt_s);

/* ALT_KF_HEALTH_* bits: HEIGHT_OK when initialised, not stuck and a reading was accepted within
 * timeout_s; OUT_OF_RANGE / REJECTED / STUCK as the latest reading left them. */
uint8_t alt_kf_health(const alt_kf_state_t *s, const alt_kf_params_t *p);

/* Layout guards for the ctypes mirrors in tests. */
size_t alt_kf_sizeof_state(void);
size_t alt_kf_sizeof_params(void);
size_t alt_kf_sizeof_input(void);
