/*
 * aligner_ins: what the C runtimes share -- the types of a master navigation solution
 * and a slave IMU sample, the return codes, the input checks, and the streaming
 * (causal) strapdown of the slave INS (algorithm in c/README.md; Python twin
 * aligner/streaming.py).
 *
 * Frames and units: body b = x forward, y right, z down; n = local-level NED on WGS-84;
 * attitude ZYX Euler (roll, pitch, yaw) rad with C_b^n = Rz(yaw) Ry(pitch) Rx(roll);
 * specific force m/s^2 and angular rate w_ib^b rad/s in body axes.
 */
#ifndef ALIGNER_INS_H
#define ALIGNER_INS_H

#include <math.h>

#ifdef __cplusplus
extern "C" {
#endif

/* Return codes (negative = error; a runtime's state is unchanged by a failed call). */
#define ALIGNER_OK 0
#define ALIGNER_ERR_ARG (-1)        /* NULL pointer or a setting out of range */
#define ALIGNER_ERR_NONFINITE (-2)  /* NaN or infinite input */
#define ALIGNER_ERR_TIME (-3)       /* time not increasing, master and slave times differ, or sample 0 not at the init time */
#define ALIGNER_ERR_DIVERGED (-4)   /* the slave INS left the small-error regime or the physical range */
#define ALIGNER_ERR_TOO_FEW (-5)    /* finish before enough epochs */
#define ALIGNER_ERR_LATITUDE (-6)   /* the master's latitude within 1e-6 rad of a pole (NED is singular there) */
#define ALIGNER_ERR_FINISHED (-7)   /* step or finish after finish */
#define ALIGNER_ERR_DT (-8)         /* time step outside [ALIGNER_MIN_DT_S, ALIGNER_MAX_DT_S] */
#define ALIGNER_ERR_RANGE (-9)      /* a finite sample outside the physical range (limits below) */
#define ALIGNER_ERR_NUMERIC (-10)   /* the update produced a non-finite value (e.g. a covariance lost definiteness) */

/* The physical range of the inputs: the limits of aligner's one validation layer
 * (aligner/core/validate.py LIMITS), so that the C runtime refuses what every reader and
 * the online API refuse. A sample outside it is refused (ALIGNER_ERR_RANGE) rather than
 * integrated: one absurd master value (a v or h of 1e300) would otherwise poison every
 * later estimate. Angles get ALIGNER_ANGLE_SLACK_RAD for values rounded when written. */
#define ALIGNER_MAX_SPECIFIC_FORCE_MPS2 600.0  /* |f| per axis: 61 g, above tactical (50 g) and MEMS ranges */
#define ALIGNER_MAX_RATE_RADPS 50.0            /* |w| per axis: 2865 deg/s, above every common gyro */
#define ALIGNER_MAX_SPEED_MPS 12000.0          /* |v| per axis: above orbital speed */
#define ALIGNER_MIN_HEIGHT_M (-12000.0)        /* below the deepest ocean */
#define ALIGNER_MAX_HEIGHT_M 1.0e6             /* low Earth orbit */
#define ALIGNER_MAX_ROLL_RAD 3.14159265358979323846    /* (-pi, pi] */
#define ALIGNER_MAX_PITCH_RAD 1.57079632679489661923   /* [-pi/2, pi/2] */
#define ALIGNER_MAX_YAW_RAD 6.28318530717958647692     /* (-pi, pi] or [0, 2 pi): both conventions; longitude too */
#define ALIGNER_ANGLE_SLACK_RAD 1e-9
#define ALIGNER_MIN_DT_S 1e-6                  /* IMU rates up to 1 MHz */
#define ALIGNER_MAX_DT_S 1.0                   /* a gap longer than this is not one strapdown step */
#define ALIGNER_POLE_MARGIN_RAD 1e-6           /* latitude limit of the NED mechanization */

/* What an IMU sample means (docs/formulation.md section 7). */
#define ALIGNER_SAMPLES_INSTANT 0   /* the rate at t_k */
#define ALIGNER_SAMPLES_MEAN_PREV 1 /* the mean over [t_{k-1}, t_k] */
#define ALIGNER_SAMPLES_MEAN_NEXT 2 /* the mean over [t_k, t_{k+1}] */

/* One navigation solution of the master. */
typedef struct {
    double t_s;             /* time, s */
    double rpy_rad[3];      /* roll, pitch, yaw, rad (ZYX) */
    double v_ned_mps[3];    /* velocity, NED, m/s */
    double lat_rad;         /* geodetic latitude, rad */
    double lon_rad;         /* longitude, rad */
    double h_m;             /* height above the WGS-84 ellipsoid, m */
} aligner_nav_t;

/* One slave IMU sample (body axes). */
typedef struct {
    double t_s;             /* time, s */
    double f_b_mps2[3];     /* specific force, m/s^2 */
    double w_ib_b_radps[3]; /* angular rate w.r.t. inertial space, rad/s */
} aligner_imu_t;

/* epochs of history kept: the rate model spans 4 samples */
#define ALIGNER_INS_HISTORY 4

/* One epoch of the INS's history (internal). */
typedef struct {
    double t_s;
    double f[3], w[3];        /* the sample of this epoch */
    double v[3], lat, h;      /* the INS at this epoch (for midpoint extrapolation) */
} aligner_ins_node_t;

/* The streaming strapdown's state: caller-owned, fixed size; treat the fields as private. */
typedef struct {
    long imu_samples;         /* ALIGNER_SAMPLES_* (a long: the struct has no padding, so copies are defined byte for byte) */
    double tab4[4][5];        /* increment weights of the uniform rate-model nodes */
    double fnode4[4][2];      /* their weights of nu'(s) at the 2 Gauss-Legendre nodes (aligner_ins.c node_weights) */
    double q[4];              /* attitude quaternion body -> NED, (w, x, y, z), at the latest epoch */
    double v[3], lat, lon, h; /* velocity m/s NED, lat rad, lon rad, h m at the latest epoch */
    aligner_ins_node_t hist[ALIGNER_INS_HISTORY]; /* epoch j (since the start) is hist[j % 4] */
    long n;                   /* epochs since the start (the start epoch included) */
} aligner_ins_t;

/* (Re)start the INS at `start` (its attitude, velocity, position) with the first sample
 * imu0 (at start's epoch; for mean-prev it covers the step before). */
void aligner_ins_start(aligner_ins_t *ins, int imu_samples, const aligner_nav_t *start, const aligner_imu_t *imu0);
/* The state at cur->t_s (one strapdown step from the latest epoch), not committed. */
void aligner_ins_propose(const aligner_ins_t *ins, const aligner_imu_t *cur, double q[4], double v[3], double pos[3]);
/* aligner_ins_propose with c_prev = aligner_dcm_from_quat of the latest attitude (ins->q), which
 * the caller has computed already (the same numbers, without computing it again). */
void aligner_ins_propose_dcm(const aligner_ins_t *ins, const aligner_imu_t *cur, const double c_prev[9], double q[4],
                             double v[3], double pos[3]);
/* Commit a proposed step (q, v, pos = lat rad, lon rad, h m). */
void aligner_ins_commit(aligner_ins_t *ins, const aligner_imu_t *cur, const double q[4], const double v[3],
                        const double pos[3]);
/* Set the attitude quaternion (w, x, y, z) of a just (re)started INS (exact where Euler
 * angles lose digits, at pitch +-90 deg). */
void aligner_ins_set_attitude(aligner_ins_t *ins, const double q[4]);
/* The time of the latest epoch, s. */
double aligner_ins_last_time(const aligner_ins_t *ins);

/* Input checks shared by the runtimes: ALIGNER_OK or the error code. */
int aligner_check_nav(const aligner_nav_t *m);              /* finite, off the poles, in range */
int aligner_check_imu(const aligner_imu_t *s);              /* finite, in range */
int aligner_check_step(double t_prev_s, double t_s);        /* increasing, dt in [MIN_DT, MAX_DT] */
int aligner_check_ins(const double q[4], const double v[3], const double pos[3]); /* the INS output in range */
/* aligner_check_imu and aligner_check_nav of one step's sample pair, and their common
 * time (ALIGNER_ERR_TIME when the master's t_s is not the slave's). */
int aligner_check_pair(const aligner_imu_t *imu, const aligner_nav_t *master);

/* The checks' usual case (everything good) as inline predicates, so that a runtime's step tests
 * its inputs without calls; the functions above find the code when one is false. Every
 * comparison is false for NaN and the infinities are out of range, so only the values without a
 * range (times, the quaternion, the longitude of the INS) need their own finiteness tests. */
static inline int aligner_nav_good(const aligner_nav_t *m)
{
    return isfinite(m->t_s) && fabs(m->lat_rad) < 1.57079632679489661923 - ALIGNER_POLE_MARGIN_RAD
           && fabs(m->v_ned_mps[0]) <= ALIGNER_MAX_SPEED_MPS && fabs(m->v_ned_mps[1]) <= ALIGNER_MAX_SPEED_MPS
           && fabs(m->v_ned_mps[2]) <= ALIGNER_MAX_SPEED_MPS
           && fabs(m->rpy_rad[0]) <= ALIGNER_MAX_ROLL_RAD + ALIGNER_ANGLE_SLACK_RAD
           && fabs(m->rpy_rad[1]) <= ALIGNER_MAX_PITCH_RAD + ALIGNER_ANGLE_SLACK_RAD
           && fabs(m->rpy_rad[2]) <= ALIGNER_MAX_YAW_RAD + ALIGNER_ANGLE_SLACK_RAD
           && fabs(m->lon_rad) <= ALIGNER_MAX_YAW_RAD + ALIGNER_ANGLE_SLACK_RAD && m->h_m >= ALIGNER_MIN_HEIGHT_M
           && m->h_m <= ALIGNER_MAX_HEIGHT_M;
}

static inline int aligner_imu_good(const aligner_imu_t *s)
{
    return isfinite(s->t_s) && fabs(s->f_b_mps2[0]) <= ALIGNER_MAX_SPECIFIC_FORCE_MPS2
           && fabs(s->f_b_mps2[1]) <= ALIGNER_MAX_SPECIFIC_FORCE_MPS2
           && fabs(s->f_b_mps2[2]) <= ALIGNER_MAX_SPECIFIC_FORCE_MPS2 && fabs(s->w_ib_b_radps[0]) <= ALIGNER_MAX_RATE_RADPS
           && fabs(s->w_ib_b_radps[1]) <= ALIGNER_MAX_RATE_RADPS && fabs(s->w_ib_b_radps[2]) <= ALIGNER_MAX_RATE_RADPS;
}

/* the INS output (q, v, pos = lat, lon, h) in range: x * 0 is 0 for every finite x and NaN
 * otherwise, one sum for the values without a range */
static inline int aligner_ins_good(const double q[4], const double v[3], const double pos[3])
{
    return q[0] * 0.0 + q[1] * 0.0 + q[2] * 0.0 + q[3] * 0.0 + pos[1] * 0.0 == 0.0
           && fabs(v[0]) <= ALIGNER_MAX_SPEED_MPS && fabs(v[1]) <= ALIGNER_MAX_SPEED_MPS
           && fabs(v[2]) <= ALIGNER_MAX_SPEED_MPS && fabs(pos[0]) < 1.57079632679489661923 - ALIGNER_POLE_MARGIN_RAD
           && pos[2] >= ALIGNER_MIN_HEIGHT_M && pos[2] <= ALIGNER_MAX_HEIGHT_M;
}

/* aligner_check_pair's and aligner_check_step's answers, their usual case inline */
static inline int aligner_check_pair_inline(const aligner_imu_t *imu, const aligner_nav_t *master)
{
    return aligner_imu_good(imu) && aligner_nav_good(master) && master->t_s == imu->t_s
               ? ALIGNER_OK : aligner_check_pair(imu, master);
}

static inline int aligner_check_step_inline(double t_prev_s, double t_s)
{
    const double dt = t_s - t_prev_s;
    return dt >= ALIGNER_MIN_DT_S && dt <= ALIGNER_MAX_DT_S ? ALIGNER_OK : aligner_check_step(t_prev_s, t_s);
}

/* Rotations (ZYX Euler, C_b^n row-major, quaternion (w, x, y, z)); C from Euler angles is the
 * generated aligner_dcm_from_euler (aligner_misalignment.h). */
double aligner_wrap_pi(double a);
/* sin and cos of x (rad): aligner_sincos_kernel's for |x| <= ALIGNER_SINCOS_LIMIT, libm's beyond
 * and for NaN; aligner.runtime.streaming.sincos is its twin, bit for bit */
void aligner_sincos(double x, double *s, double *c);
void aligner_quat_from_euler(const double rpy[3], double q[4]);
void aligner_euler_from_quat(const double q[4], double rpy[3]);
void aligner_dcm_from_quat(const double q[4], double c[9]);
void aligner_euler_from_dcm(const double c[9], double rpy[3]);
void aligner_rotvec_quat(const double v[3], double q[4]);
void aligner_quat_mul(const double a[4], const double b[4], double out[4]); /* C(a b) = C(a) C(b) */
/* eps (rad) with C_slave = exp([eps x]) C_master: the rotation vector of q_slave conj(q_master)
 * (no singularity at pitch +-90 deg, unlike a log map of Euler angles; aligner.streaming.rotvec_between) */
void aligner_rotvec_between(const double q_master[4], const double q_slave[4], double eps[3]);

/* sin and cos of x (rad) together, |x| <= ALIGNER_SINCOS_LIMIT, for the runtimes' per-epoch
 * angles (the master's attitude and latitude, the strapdown's latitude); inline, so that the
 * four of the master's angles run without calls and interleave. fdlibm's method (k_sin.c,
 * k_cos.c, e_rem_pio2.c) without its extra-precision tail: n = nearest integer to x 2/pi;
 * r = x - n pi/2 in two parts (the first part, 33 bits of pi/2, times n and subtracted from
 * x exactly for |n| < 2^20); sin and cos of r in [-pi/4, pi/4] by fdlibm's polynomials
 * (|error| <= 2^-58 relative); the quadrant n mod 4 swaps and negates. Error at most 3e-16
 * absolute (r is off by at most half an ulp of r plus |n| 2e-21 for the dropped third part
 * of pi/2; tests/test_streaming_trig.py measures 1.1e-16 against mpmath). The same
 * arithmetic as its Python twin, so that C and Python agree bit for bit without relying on
 * numpy's sin being libm's. */
#define ALIGNER_SINCOS_LIMIT 1e3
static inline void aligner_sincos_kernel(double x, double *s, double *c)
{
    /* (y + 1.5 2^52) - 1.5 2^52 rounds y to an integer; 2/pi; pi/2 in two parts */
    const double fn = (x * 0.6366197723675814 + 6755399441055744.0) - 6755399441055744.0;
    const unsigned int quad = (unsigned int)((long)fn + 1024L) & 3u;
    const double r = (x - fn * 1.5707963267341256) - fn * 6.077100506506192e-11;
    const double z = r * r;
    const double sr = r + z * r * (-0.16666666666666632 + z * (0.00833333333332249 + z * (-0.0001984126982985795
            + z * (2.7557313707070068e-06 + z * (-2.5050760253406863e-08 + z * 1.58969099521155e-10)))));
    const double w = z * z, hz = 0.5 * z, ww = 1.0 - hz;
    const double cr = ww + (((1.0 - ww) - hz) + z * (z * (0.0416666666666666 + z * (-0.001388888888887411
            + z * 2.480158728947673e-05)) + w * w * (-2.7557314351390663e-07 + z * (2.087572321298175e-09
            + z * -1.1359647557788195e-11))));
    *s = quad == 0u ? sr : (quad == 1u ? cr : (quad == 2u ? -sr : -cr));
    *c = quad == 0u ? cr : (quad == 1u ? -sr : (quad == 2u ? -cr : sr));
}

/* aligner_sincos, inline where |x| <= ALIGNER_SINCOS_LIMIT */
static inline void aligner_sincos_fast(double x, double *s, double *c)
{
    if (x >= -ALIGNER_SINCOS_LIMIT && x <= ALIGNER_SINCOS_LIMIT) {
        aligner_sincos_kernel(x, s, c);
    } else {
        aligner_sincos(x, s, c);
    }
}

/* sin and cos of four angles x[0..3] (rad), each the bit-for-bit value of aligner_sincos_fast
 * (the master's three Euler angles and latitude, once per epoch). With GCC or clang two angles at
 * a time in SIMD registers (vector extensions): the kernel's operations in the same order on
 * each lane, the quadrant n mod 4 read from the low bits of x 2/pi + 1.5 2^52 (= 1.5 2^52 + n
 * exactly, and 1.5 2^52 is a multiple of 4), the swap and the negations as bit masks, which
 * are exactly the kernel's choices and unary minus. Any angle beyond ALIGNER_SINCOS_LIMIT or
 * NaN: all four by aligner_sincos_fast. */
#if defined(__GNUC__) || defined(__clang__)
typedef double aligner_v2d_t __attribute__((vector_size(16)));
typedef long long aligner_v2i_t __attribute__((vector_size(16)));
static inline void aligner_sincos2_kernel(aligner_v2d_t x, aligner_v2d_t *s, aligner_v2d_t *c)
{
    const aligner_v2d_t big = {6755399441055744.0, 6755399441055744.0};
    const aligner_v2d_t t = x * 0.6366197723675814 + big;
    const aligner_v2d_t fn = t - big;
    const aligner_v2i_t quad = (aligner_v2i_t)t & 3;
    const aligner_v2d_t r = (x - fn * 1.5707963267341256) - fn * 6.077100506506192e-11;
    const aligner_v2d_t z = r * r;
    const aligner_v2d_t sr = r + z * r * (-0.16666666666666632 + z * (0.00833333333332249 + z * (-0.0001984126982985795
            + z * (2.7557313707070068e-06 + z * (-2.5050760253406863e-08 + z * 1.58969099521155e-10)))));
    const aligner_v2d_t w = z * z, hz = 0.5 * z, ww = 1.0 - hz;
    const aligner_v2d_t cr = ww + (((1.0 - ww) - hz) + z * (z * (0.0416666666666666 + z * (-0.001388888888887411
            + z * 2.480158728947673e-05)) + w * w * (-2.7557314351390663e-07 + z * (2.087572321298175e-09
            + z * -1.1359647557788195e-11))));
    /* odd quadrants swap sin and cos; quadrants 2, 3 negate sin, 1, 2 negate cos */
    const aligner_v2i_t zero = {0, 0}, swap = zero - (quad & 1); /* all ones where odd (SSE2 has no 64-bit ==) */
    const aligner_v2i_t sri = (aligner_v2i_t)sr, cri = (aligner_v2i_t)cr;
    const aligner_v2i_t neg_s = (quad & 2) << 62, neg_c = ((quad + 1) & 2) << 62;
    *s = (aligner_v2d_t)(((swap & cri) | (~swap & sri)) ^ neg_s);
    *c = (aligner_v2d_t)(((swap & sri) | (~swap & cri)) ^ neg_c);
}
#endif

static inline void aligner_sincos4(const double x[4], double s[4], double c[4])
{
    int i;
#if defined(__GNUC__) || defined(__clang__)
    if (x[0] >= -ALIGNER_SINCOS_LIMIT && x[0] <= ALIGNER_SINCOS_LIMIT && x[1] >= -ALIGNER_SINCOS_LIMIT
        && x[1] <= ALIGNER_SINCOS_LIMIT && x[2] >= -ALIGNER_SINCOS_LIMIT && x[2] <= ALIGNER_SINCOS_LIMIT
        && x[3] >= -ALIGNER_SINCOS_LIMIT && x[3] <= ALIGNER_SINCOS_LIMIT) {
        const aligner_v2d_t x01 = {x[0], x[1]}, x23 = {x[2], x[3]};
        aligner_v2d_t s01, c01, s23, c23;
        aligner_sincos2_kernel(x01, &s01, &c01);
        aligner_sincos2_kernel(x23, &s23, &c23);
        s[0] = s01[0];
        s[1] = s01[1];
        s[2] = s23[0];
        s[3] = s23[1];
        c[0] = c01[0];
        c[1] = c01[1];
        c[2] = c23[0];
        c[3] = c23[1];
        return;
    }
#endif
    for (i = 0; i < 4; i++) {
        aligner_sincos_fast(x[i], &s[i], &c[i]);
    }
}

/* aligner_dcm_from_quat inline (C_b^n, row-major, of a unit quaternion), for the runtimes' step */
static inline void aligner_dcm_of_quat(const double q[4], double c[9])
{
    const double w = q[0], x = q[1], y = q[2], z = q[3];
    c[0] = 1.0 - 2.0 * (y * y + z * z);
    c[1] = 2.0 * (x * y - w * z);
    c[2] = 2.0 * (x * z + w * y);
    c[3] = 2.0 * (x * y + w * z);
    c[4] = 1.0 - 2.0 * (x * x + z * z);
    c[5] = 2.0 * (y * z - w * x);
    c[6] = 2.0 * (x * z - w * y);
    c[7] = 2.0 * (y * z + w * x);
    c[8] = 1.0 - 2.0 * (x * x + y * y);
}

/* 3-vector helpers shared by the runtimes, defined here (static inline) so that every file
 * inlines them: a call into another translation unit for each 3-vector was 3 % of the
 * differential step's instructions. An element-wise copy (not a loop, which a compiler may
 * turn into a libc memmove call) and whether all three are finite. */
#if defined(__GNUC__) || defined(__clang__)
/* two doubles at any 8-byte alignment, aliasing doubles (as SSE2's unaligned loads and stores:
 * one instruction for the first two elements) */
typedef double aligner_v2du_t __attribute__((vector_size(16), aligned(8), may_alias));
static inline void aligner_copy3(const double a[3], double out[3])
{
    const aligner_v2du_t a01 = *(const aligner_v2du_t *)a;
    const double a2 = a[2];
    *(aligner_v2du_t *)out = a01;
    out[2] = a2;
}
#else
static inline void aligner_copy3(const double a[3], double out[3])
{
    out[0] = a[0];
    out[1] = a[1];
    out[2] = a[2];
}
#endif

static inline int aligner_finite3(const double a[3])
{
    /* x * 0 is 0 for every finite x and NaN for an infinity or NaN: one test for the three */
    return a[0] * 0.0 + a[1] * 0.0 + a[2] * 0.0 == 0.0;
}
/* epoch k of a whole record in the packed arrays of the run functions (aligner_runtime_run,
 * aligner_kf_run): t_s[k] s; imu row k (6: f_b m/s^2, w_ib_b rad/s); nav row k (9: roll,
 * pitch, yaw rad, v_NED m/s, lat, lon rad, h m) into the slave sample s and the master m */
static inline void aligner_unpack_epoch(const double *t_s, const double *imu, const double *nav, long k,
                                        aligner_imu_t *s, aligner_nav_t *m)
{
    const double *p = nav + 9 * k, *u = imu + 6 * k;
    int i;
    for (i = 0; i < 3; i++) {
        m->rpy_rad[i] = p[i];
        m->v_ned_mps[i] = p[3 + i];
        s->f_b_mps2[i] = u[i];
        s->w_ib_b_radps[i] = u[3 + i];
    }
    m->t_s = t_s[k];
    m->lat_rad = p[6];
    m->lon_rad = p[7];
    m->h_m = p[8];
    s->t_s = t_s[k];
}

#ifdef __cplusplus
}
#endif

#endif /* ALIGNER_INS_H */
