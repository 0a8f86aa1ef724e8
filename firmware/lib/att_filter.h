/* Attitude filter: Mahony complementary filter on a unit quaternion from gyro + accelerometer
 * (Mahony, Hamel, Pflimlin 2008, "explicit complementary filter", without magnetometer).
 * Roll and pitch are corrected from the accelerometer when its magnitude is near g; yaw is the
 * integrated gyro rate and drifts (no magnetometer). Also: gyro-bias estimate (the filter's
 * integral term, plus a calibration helper for samples at rest). Body FRD relative to world NED,
 * pitch positive nose up; the accelerometer gives specific force (level at rest: (0, 0, -g)). */
#pragma once
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define ATT_GRAVITY_M_S2 9.80665f

/* Health bit; equal to BLIMP_ESTIMATOR_ATTITUDE_OK of mavlink_dialect/blimp.xml. */
#define ATT_FILTER_HEALTH_OK 0x01u

typedef struct {
    float kp;             /* [1/s] accelerometer correction gain (attitude error -> rate), >= 0 */
    float ki;             /* [1/s^2] gyro-bias integral gain, >= 0 (0 freezes the bias) */
    float acc_tol_m_s2;   /* [m/s^2] accel correction used only when | |f| - g | < this */
    float bias_max_rad_s; /* [rad/s] clamp of each gyro-bias component */
    float acc_timeout_s;  /* [s] health OK only if accel correction was used within this time */
} att_filter_params_t;

typedef struct {
    float gyro_rad_s[3];  /* [rad/s] body FRD raw angular rate (bias not removed) */
    float accel_m_s2[3];  /* [m/s^2] body FRD specific force */
} att_filter_input_t;

typedef struct {
    float q[4];              /* body-to-NED unit quaternion (w, x, y, z) */
    float bias_rad_s[3];     /* [rad/s] body FRD gyro-bias estimate (subtracted from the gyro) */
    float roll_rad;          /* [rad] outputs of the last update, FRD relative to NED */
    float pitch_rad;         /* [rad] positive nose up */
    float yaw_rad;           /* [rad] (-pi, pi], integrated gyro only: drifts */
    float rate_rad_s[3];     /* [rad/s] body FRD bias-corrected rates */
    float since_acc_s;       /* [s] time since the accel correction was last used */
    float settle_s;          /* [s] left of the fast-settling phase that follows an init */
    uint32_t rejected_inputs;/* updates refused: non-finite input or bad dt (saturates) */
    bool initialised;        /* the attitude has been set (from accel or att_filter_init) */
    bool acc_used;           /* the last update used the accelerometer correction */
} att_filter_state_t;

/* Fast settling: for ATT_SETTLE_S after an init the correction gain is ATT_SETTLE_GAIN * kp and
 * the bias is not learnt, so a wrong initial attitude is not absorbed into the bias estimate.
 * Outside it the bias is learnt only while the accel error is below ATT_BIAS_LEARN_ERR (sine of
 * the tilt error): a large error is attitude, not bias. */
#define ATT_SETTLE_S 2.0f
#define ATT_SETTLE_GAIN 10.0f
#define ATT_BIAS_LEARN_ERR 0.1f

/* Forget everything: not initialised, zero bias. The first update whose accelerometer reads
 * close to g sets roll and pitch directly from it (yaw 0); until then updates only count time. */
void att_filter_reset(att_filter_state_t *s);

/* Start from a given attitude (e.g. a deliberately wrong guess in tests), keeping the bias;
 * starts the fast-settling phase. */
void att_filter_init(att_filter_state_t *s, float roll_rad, float pitch_rad, float yaw_rad);

/* One step: integrate the bias-corrected gyro over dt_s, correct roll/pitch (and the bias) from
 * the accelerometer when usable, refresh the outputs. Returns false (state unchanged apart from
 * rejected_inputs) when an input is NaN/Inf or dt_s is not in (0, 1]. */
bool att_filter_update(att_filter_state_t *s, const att_filter_params_t *p,
                       const att_filter_input_t *in, float dt_s);

/* ATT_FILTER_HEALTH_OK when initialised and the accel correction was used within acc_timeout_s. */
uint8_t att_filter_health(const att_filter_state_t *s, const att_filter_params_t *p);

/* [m/s^2] vertical acceleration, up positive, gravity removed: the body specific force rotated to
 * NED with the current attitude, minus the at-rest reading. Input of alt_kf_predict. */
float att_filter_accel_up_m_s2(const att_filter_state_t *s, const float accel_m_s2[3]);

/* Gyro-bias calibration at rest: feed samples, then read the mean gyro as the bias. Any sample
 * that moves (gyro or accel away from the first sample by more than the tolerances) or is not
 * finite marks the run as moved; restart it with att_gyro_cal_reset. */
typedef struct {
    uint32_t samples_needed; /* number of still samples for a result, >= 1 */
    float gyro_tol_rad_s;    /* [rad/s] largest gyro deviation from the first sample */
    float acc_tol_m_s2;      /* [m/s^2] largest accel deviation from the first sample */
} att_gyro_cal_params_t;

typedef struct {
    float sum_rad_s[3];      /* [rad] sum of gyro samples */
    float first_gyro_rad_s[3];
    float first_acc_m_s2[3];
    uint32_t count;          /* samples accumulated */
    bool moved;              /* a sample failed the stillness test */
} att_gyro_cal_t;

typedef enum {
    ATT_GYRO_CAL_RUNNING = 0, /* need more samples */
    ATT_GYRO_CAL_DONE = 1,    /* bias_out holds the result */
    ATT_GYRO_CAL_MOVED = 2,   /* the vehicle moved: no result; reset and retry */
} att_gyro_cal_result_t;

void att_gyro_cal_reset(att_gyro_cal_t *c);
/* Adds one IMU sample; when DONE writes the mean gyro to bias_out[3] (may be NULL otherwise). */
att_gyro_cal_result_t att_gyro_cal_add(att_gyro_cal_t *c, const att_gyro_cal_params_t *p,
                                       const att_filter_input_t *in, float bias_out[3]);
/* Install a calibrated bias (clamped to bias_max_rad_s). */
void att_filter_set_bias(att_filter_state_t *s, const att_filter_params_t *p,
                         const float bias_rad_s[3]);

/* Layout guards for the ctypes mirrors in tests. */
size_t att_filter_sizeof_state(void);
size_t att_filter_sizeof_params(void);
size_t att_filter_sizeof_input(void);
size_t att_gyro_cal_sizeof(void);
