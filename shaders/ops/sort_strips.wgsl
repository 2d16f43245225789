// sort.wgsl's passes laid out for CPU adapters: one workgroup of 8
// invocations per block of 2048 keys, each invocation counting and then
// placing a contiguous run of 256 keys one after another, its 16 digit
// counters in four vec4 registers (compared against 0..15, never indexed
// by the digit: llvmpipe keeps a dynamically indexed array in scratch
// memory and reads it lane by lane, as it reads every workgroup array,
// which the scan of sort.wgsl does 32 times per key). Same contract: per
// pass, counts[d * blocks + b] of each block's digits, one exclusive scan
// over them (ops/scan.wgsl), then a stable scatter; a key's rank among its
// block's equal digits counts the runs of the invocations before it.

//#include "common/sort.wgsl"

const LANES: u32 = 8u;
const RUN: u32 = 256u;
const BLOCK: u32 = 2048u;
// Each invocation's 16 digit counts, four to a vector.
var<workgroup> lane_counts: array<array<vec4<u32>, 4>, LANES>;

const D0: vec4<u32> = vec4<u32>(0u, 1u, 2u, 3u);
const D1: vec4<u32> = vec4<u32>(4u, 5u, 6u, 7u);
const D2: vec4<u32> = vec4<u32>(8u, 9u, 10u, 11u);
const D3: vec4<u32> = vec4<u32>(12u, 13u, 14u, 15u);
const ZERO: vec4<u32> = vec4<u32>(0u);
const ONE: vec4<u32> = vec4<u32>(1u);

// The run of invocation `lane` in `block`: [start, end).
fn run_of(block: u32, lane: u32) -> vec2<u32> {
    let start = block * BLOCK + lane * RUN;
    return vec2<u32>(start, min(start + RUN, p.n));
}

// Counts the digits of a run into lane_counts[lane].
fn count_run(run: vec2<u32>, lane: u32) {
    var c0 = ZERO;
    var c1 = ZERO;
    var c2 = ZERO;
    var c3 = ZERO;
    for (var i = run.x; i < run.y; i++) {
        let d = vec4<u32>(digit(keys_in[i]));
        c0 += select(ZERO, ONE, d == D0);
        c1 += select(ZERO, ONE, d == D1);
        c2 += select(ZERO, ONE, d == D2);
        c3 += select(ZERO, ONE, d == D3);
    }
    lane_counts[lane][0] = c0;
    lane_counts[lane][1] = c1;
    lane_counts[lane][2] = c2;
    lane_counts[lane][3] = c3;
}

// counts[d * blocks + b] = number of keys of block b with digit d.
@compute @workgroup_size(8)
fn sort_count(
    @builtin(local_invocation_index) lane: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let block = block_id(wid, nwg);
    count_run(run_of(block, lane), lane);
    workgroupBarrier();
    // Invocation q < 4 sums digits 4q..4q+3 over the runs.
    if lane < 4u && block < p.blocks {
        var sum = ZERO;
        for (var l = 0u; l < LANES; l++) {
            sum += lane_counts[l][lane];
        }
        for (var c = 0u; c < 4u; c++) {
            counts[(4u * lane + c) * p.blocks + block] = sum[c];
        }
    }
}

// With `counts` scanned, writes each key and value to its place.
@compute @workgroup_size(8)
fn sort_scatter(
    @builtin(local_invocation_index) lane: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let block = block_id(wid, nwg);
    let run = run_of(block, lane);
    count_run(run, lane);
    workgroupBarrier();
    if block >= p.blocks {
        return;
    }
    // Where this run's keys of each digit start: the block's start for the
    // digit plus the earlier runs' counts.
    var b0 = ZERO;
    var b1 = ZERO;
    var b2 = ZERO;
    var b3 = ZERO;
    for (var l = 0u; l < lane; l++) {
        b0 += lane_counts[l][0];
        b1 += lane_counts[l][1];
        b2 += lane_counts[l][2];
        b3 += lane_counts[l][3];
    }
    let stride = p.blocks;
    b0 += vec4<u32>(counts[block], counts[stride + block], counts[2u * stride + block], counts[3u * stride + block]);
    b1 += vec4<u32>(counts[4u * stride + block], counts[5u * stride + block], counts[6u * stride + block], counts[7u * stride + block]);
    b2 += vec4<u32>(counts[8u * stride + block], counts[9u * stride + block], counts[10u * stride + block], counts[11u * stride + block]);
    b3 += vec4<u32>(counts[12u * stride + block], counts[13u * stride + block], counts[14u * stride + block], counts[15u * stride + block]);
    for (var i = run.x; i < run.y; i++) {
        let key = keys_in[i];
        let d = vec4<u32>(digit(key));
        let m0 = d == D0;
        let m1 = d == D1;
        let m2 = d == D2;
        let m3 = d == D3;
        let at = dot(select(ZERO, b0, m0) + select(ZERO, b1, m1) + select(ZERO, b2, m2) + select(ZERO, b3, m3), ONE);
        b0 += select(ZERO, ONE, m0);
        b1 += select(ZERO, ONE, m1);
        b2 += select(ZERO, ONE, m2);
        b3 += select(ZERO, ONE, m3);
        keys_out[at] = key;
        values_out[at] = values_in[i];
    }
}
