// Exact 64.64 fixed-point phase and the two ways of turning it into cos/sin.
//
// A frequency is its cycles per tick c = f*Q as a 128-bit binary fraction (hi, lo); the
// phase of tick n is the top 64 bits of n*C mod 2^128 (probing/phase.py):
//     w = n*hi + mul_hi(n, lo)          (wrapping ulong arithmetic, exact)
// and w / 2^64 cycles is the phase.  Everything below works on w only.
//
// Build options:
//   -D FP_FLOAT64      cos/sin in double of w's signed view times 2*pi/2^64; sums in double.
//   -D FP_FIXED        no double on the device: e^{-i theta} = table[top TABLE_BITS bits of w]
//                      (float32, correctly rounded from double on the host) times a short
//                      polynomial of the remaining angle delta < 2*pi/2^TABLE_BITS; sums are
//                      compensated float32 (TwoSum: value = sum + err).
//   -D LF=.. -D LT=..  work-group shape: LF frequencies x LT tick lanes.

inline ulong phase_word(const ulong n, const ulong hi, const ulong lo)
{
    return n * hi + mul_hi(n, lo);
}

// Word of grid point k: start + k*step mod 2^128, without accumulation (phase.grid_words).
inline void grid_word(const ulong s_hi, const ulong s_lo, const ulong d_hi, const ulong d_lo,
                      const ulong k, ulong *hi, ulong *lo)
{
    const ulong low = s_lo + k * d_lo;
    *hi = s_hi + k * d_hi + mul_hi(k, d_lo) + (low < s_lo ? 1UL : 0UL);
    *lo = low;
}

#if defined(FP_FLOAT64)
#pragma OPENCL EXTENSION cl_khr_fp64 : enable

typedef double2 acc_t;                 // (sum cos, sum sin)
#define ACC_ZERO ((double2)(0.0, 0.0))
#define TABLE_SIZE 1
#define RAD_PER_WORD 0x1.921fb54442d18p-62     // 2*pi/2^64 in double (= numpy's)

inline void acc_add(acc_t *a, const ulong w, __local const float2 *table)
{
    const double theta = (double)as_long(w) * RAD_PER_WORD;  // [-pi, pi)
    double c;
    const double s = sincos(theta, &c);
    *a += (double2)(c, s);
}

inline acc_t acc_merge(const acc_t a, const acc_t b)
{
    return a + b;
}

#elif defined(FP_FIXED)

#ifndef TABLE_BITS
#define TABLE_BITS 10
#endif
#define TABLE_SIZE (1 << TABLE_BITS)
#define REM_BITS (64 - TABLE_BITS)
#define RAD_PER_WORD_F 0x1.921fb6p-62f                // 2*pi/2^64 in float

typedef float4 acc_t;                  // (sum cos, its error, sum sin, its error)
#define ACC_ZERO ((float4)(0.0f, 0.0f, 0.0f, 0.0f))

// Knuth's TwoSum: s + e gains x, with the rounding error of s kept exactly in e.
inline void two_sum(float *s, float *e, const float x)
{
    const float t = *s + x;
    const float z = t - *s;
    *e += (*s - (t - z)) + (x - z);
    *s = t;
}

inline void acc_add(acc_t *a, const ulong w, __local const float2 *table)
{
    // theta = 2*pi*w/2^64 = 2*pi*j/2^T + delta, j = top T bits, 0 <= delta < 2*pi/2^T.
    const float2 t = table[w >> REM_BITS];            // (cos, sin)(2*pi*j/2^T)
    const float d = convert_float(w & ((1UL << REM_BITS) - 1)) * RAD_PER_WORD_F;
    const float h = 0.5f * d * d;                     // 1 - cos(delta), error < delta^4/24
    const float sd = d - d * h * (1.0f / 3.0f);       // sin(delta),     error < delta^5/120
    // cos(theta) = ct*cos(d) - st*sin(d), sin(theta) = st*cos(d) + ct*sin(d), written as
    // small corrections to the table value so that rounding stays at the float32 ulp.
    const float c = t.x - (t.x * h + t.y * sd);
    const float s = t.y + (t.x * sd - t.y * h);
    float sx = a->x, ex = a->y, sz = a->z, ez = a->w;
    two_sum(&sx, &ex, c);
    two_sum(&sz, &ez, s);
    *a = (float4)(sx, ex, sz, ez);
}

inline acc_t acc_merge(const acc_t a, const acc_t b)
{
    float sx = a.x, ex = a.y + b.y, sz = a.z, ez = a.w + b.w;
    two_sum(&sx, &ex, b.x);
    two_sum(&sz, &ez, b.z);
    return (float4)(sx, ex, sz, ez);
}

#else
#error "build with -D FP_FLOAT64 or -D FP_FIXED"
#endif
