// Stable LSD radix sort of u32 keys with u32 values, 4 bits per pass,
// reduce-then-scan (as FidelityFX and brush v0.3 do): per block of 1024
// keys a digit histogram, one exclusive scan over all (digit, block) counts,
// then a scatter that ranks each key among the equal digits of its block in
// input order. No workgroup waits on another (no decoupled look-back), so it
// runs on software rasterizers that give no forward-progress guarantee.

//#include "common/sort.wgsl"

const WG: u32 = 256u;
const PER_THREAD: u32 = 4u;
const BLOCK: u32 = 1024u;
var<workgroup> histogram: array<atomic<u32>, DIGITS>;
var<workgroup> ranks: array<array<u32, WG>, DIGITS>;

// counts[d * blocks + b] = number of keys of block b with digit d.
@compute @workgroup_size(WG)
fn sort_count(
    @builtin(local_invocation_index) t: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let block = block_id(wid, nwg);
    if t < DIGITS {
        atomicStore(&histogram[t], 0u);
    }
    workgroupBarrier();
    for (var k = 0u; k < PER_THREAD; k++) {
        let i = block * BLOCK + t * PER_THREAD + k;
        if i < p.n {
            atomicAdd(&histogram[digit(keys_in[i])], 1u);
        }
    }
    workgroupBarrier();
    if t < DIGITS && block < p.blocks {
        counts[t * p.blocks + block] = atomicLoad(&histogram[t]);
    }
}

// With `counts` scanned, writes each key and value to its place.
@compute @workgroup_size(WG)
fn sort_scatter(
    @builtin(local_invocation_index) t: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let block = block_id(wid, nwg);
    let base = block * BLOCK + t * PER_THREAD;
    var own: array<u32, DIGITS>;
    for (var d = 0u; d < DIGITS; d++) {
        own[d] = 0u;
    }
    for (var k = 0u; k < PER_THREAD; k++) {
        let i = base + k;
        if i < p.n {
            own[digit(keys_in[i])] += 1u;
        }
    }
    for (var d = 0u; d < DIGITS; d++) {
        ranks[d][t] = own[d];
    }
    workgroupBarrier();
    // Inclusive scan over the threads, every digit at once.
    for (var step = 1u; step < WG; step <<= 1u) {
        var add: array<u32, DIGITS>;
        for (var d = 0u; d < DIGITS; d++) {
            add[d] = select(0u, ranks[d][t - min(step, t)], t >= step);
        }
        workgroupBarrier();
        for (var d = 0u; d < DIGITS; d++) {
            ranks[d][t] += add[d];
        }
        workgroupBarrier();
    }
    var before: array<u32, DIGITS>;
    for (var d = 0u; d < DIGITS; d++) {
        before[d] = ranks[d][t] - own[d];
    }
    for (var k = 0u; k < PER_THREAD; k++) {
        let i = base + k;
        if i < p.n {
            let key = keys_in[i];
            let d = digit(key);
            let at = counts[d * p.blocks + block] + before[d];
            before[d] += 1u;
            keys_out[at] = key;
            values_out[at] = values_in[i];
        }
    }
}
