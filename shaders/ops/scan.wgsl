// Exclusive prefix sum of u32 words, reduce-then-scan: each workgroup scans
// its block of 1024 words and writes the block's total; the totals are
// scanned the same way (by the host, recursively) and added back. No
// workgroup waits on another, so it needs no forward-progress guarantee and
// runs on software rasterizers.

const WG: u32 = 256u;
const PER_THREAD: u32 = 4u;
const BLOCK: u32 = 1024u;

struct ScanParams {
    n: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> p: ScanParams;
@group(0) @binding(1) var<storage, read_write> data: array<u32>;
@group(0) @binding(2) var<storage, read_write> totals: array<u32>;

var<workgroup> sums: array<u32, WG>;

fn block_id(wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wid.x + wid.y * nwg.x;
}

@compute @workgroup_size(WG)
fn scan_blocks(
    @builtin(local_invocation_index) t: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let block = block_id(wid, nwg);
    let base = block * BLOCK + t * PER_THREAD;
    var v: array<u32, PER_THREAD>;
    var local = 0u;
    for (var k = 0u; k < PER_THREAD; k++) {
        let i = base + k;
        v[k] = select(0u, data[min(i, p.n - 1u)], i < p.n);
        local += v[k];
    }
    sums[t] = local;
    workgroupBarrier();
    // Hillis-Steele inclusive scan of the thread sums.
    for (var step = 1u; step < WG; step <<= 1u) {
        let other = select(0u, sums[t - min(step, t)], t >= step);
        workgroupBarrier();
        sums[t] += other;
        workgroupBarrier();
    }
    var running = sums[t] - local;
    for (var k = 0u; k < PER_THREAD; k++) {
        let i = base + k;
        if i < p.n {
            data[i] = running;
        }
        running += v[k];
    }
    if t == WG - 1u {
        totals[block] = sums[t];
    }
}

@compute @workgroup_size(WG)
fn add_offsets(
    @builtin(local_invocation_index) t: u32,
    @builtin(workgroup_id) wid: vec3<u32>,
    @builtin(num_workgroups) nwg: vec3<u32>,
) {
    let block = block_id(wid, nwg);
    let offset = totals[block];
    for (var k = 0u; k < PER_THREAD; k++) {
        let i = block * BLOCK + t * PER_THREAD + k;
        if i < p.n {
            data[i] += offset;
        }
    }
}
