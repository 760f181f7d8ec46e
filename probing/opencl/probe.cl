// Direct Fourier-probing sums S_k = sum_j e^{-i theta(n_j, k)} as (sum cos, sum sin) pairs.
// Needs phase.cl first.
//
// Work-group: LF frequencies (dimension 0) x LT tick lanes (dimension 1).  The group walks
// its range of ticks in tiles of TILE = LF*LT ticks staged in local memory (one load per
// work-item); lane l takes tile entries l, l+LT, ...; the LT partial sums of a frequency are
// then reduced in local memory.  Dimension 1 of the NDRange enumerates tick chunks
// (probe_words, probe_grid: partial sums out[g, k], added on the host) or pixels
// (probe_pixels: out[p, k]).

#define TILE (LF * LT)

inline void load_table(__local float2 *ltab, __global const float2 *table)
{
#if TABLE_SIZE > 1
    const uint lid = get_local_id(1) * LF + get_local_id(0);
    for (uint i = lid; i < TABLE_SIZE; i += TILE)
        ltab[i] = table[i];
    barrier(CLK_LOCAL_MEM_FENCE);
#endif
}

// Sum over ticks[begin:end) for one frequency; called by the whole group (uniform range).
inline acc_t sum_ticks(const ulong hi, const ulong lo, __global const ulong *ticks,
                       const ulong begin, const ulong end, __local ulong *tile,
                       __local const float2 *ltab)
{
    const uint lt = get_local_id(1);
    const uint lid = lt * LF + get_local_id(0);
    acc_t a = ACC_ZERO;
    for (ulong base = begin; base < end; base += TILE) {
        const ulong i = base + lid;
        tile[lid] = i < end ? ticks[i] : 0UL;
        barrier(CLK_LOCAL_MEM_FENCE);
        const uint nt = (uint)min((ulong)TILE, end - base);
        for (uint j = lt; j < nt; j += LT)
            acc_add(&a, phase_word(tile[j], hi, lo), ltab);
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    return a;
}

// Tree reduction over the LT lanes (LT a power of two); every work-item gets the total.
inline acc_t reduce_lanes(acc_t a, __local acc_t *red)
{
    const uint lf = get_local_id(0), lt = get_local_id(1);
    red[lt * LF + lf] = a;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (uint s = LT / 2; s > 0; s >>= 1) {
        if (lt < s)
            red[lt * LF + lf] = acc_merge(red[lt * LF + lf], red[(lt + s) * LF + lf]);
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    return red[lf];
}

// Frequencies given by their words; out[g*k_count + k] = partial sum over chunk g.
__kernel __attribute__((reqd_work_group_size(LF, LT, 1)))
void probe_words(__global const ulong *ticks, const ulong m, const ulong chunk,
                 __global const ulong *hi, __global const ulong *lo, const uint k_count,
                 __global const float2 *table, __global acc_t *out)
{
    __local ulong tile[TILE];
    __local acc_t red[TILE];
    __local float2 ltab[TABLE_SIZE];
    load_table(ltab, table);
    const uint k = get_global_id(0);
    const ulong g = get_group_id(1);
    const ulong h = k < k_count ? hi[k] : 0UL;
    const ulong l = k < k_count ? lo[k] : 0UL;
    const ulong begin = min(m, g * chunk), end = min(m, begin + chunk);
    const acc_t a = reduce_lanes(sum_ticks(h, l, ticks, begin, end, tile, ltab), red);
    if (get_local_id(1) == 0 && k < k_count)
        out[g * k_count + k] = a;
}

// Frequencies on the grid start + k*step (128-bit words); only four ulongs describe a band.
__kernel __attribute__((reqd_work_group_size(LF, LT, 1)))
void probe_grid(__global const ulong *ticks, const ulong m, const ulong chunk,
                const ulong s_hi, const ulong s_lo, const ulong d_hi, const ulong d_lo,
                const uint k_count, __global const float2 *table, __global acc_t *out)
{
    __local ulong tile[TILE];
    __local acc_t red[TILE];
    __local float2 ltab[TABLE_SIZE];
    load_table(ltab, table);
    const uint k = get_global_id(0);
    const ulong g = get_group_id(1);
    ulong h, l;
    grid_word(s_hi, s_lo, d_hi, d_lo, (ulong)k, &h, &l);
    const ulong begin = min(m, g * chunk), end = min(m, begin + chunk);
    const acc_t a = reduce_lanes(sum_ticks(h, l, ticks, begin, end, tile, ltab), red);
    if (get_local_id(1) == 0 && k < k_count)
        out[g * k_count + k] = a;
}

// Many streams at once: pixel p owns ticks[offsets[p]:offsets[p+1]); out[p*k_count + k].
__kernel __attribute__((reqd_work_group_size(LF, LT, 1)))
void probe_pixels(__global const ulong *ticks, __global const ulong *offsets,
                  __global const ulong *hi, __global const ulong *lo, const uint k_count,
                  __global const float2 *table, __global acc_t *out)
{
    __local ulong tile[TILE];
    __local acc_t red[TILE];
    __local float2 ltab[TABLE_SIZE];
    load_table(ltab, table);
    const uint k = get_global_id(0);
    const ulong p = get_group_id(1);
    const ulong h = k < k_count ? hi[k] : 0UL;
    const ulong l = k < k_count ? lo[k] : 0UL;
    const acc_t a = reduce_lanes(sum_ticks(h, l, ticks, offsets[p], offsets[p + 1], tile, ltab),
                                 red);
    if (get_local_id(1) == 0 && k < k_count)
        out[p * k_count + k] = a;
}
