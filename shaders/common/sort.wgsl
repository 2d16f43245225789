// The interface both radix sorts share (src/ops/sort.rs writes the block):
// the pass's digit shift, the key count and the block count; keys and
// values in, the (digit, block) counts, keys and values out.

const DIGITS: u32 = 16u;

struct SortParams {
    n: u32,
    shift: u32,
    blocks: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> p: SortParams;
@group(0) @binding(1) var<storage, read> keys_in: array<u32>;
@group(0) @binding(2) var<storage, read_write> counts: array<u32>;

@group(0) @binding(3) var<storage, read> values_in: array<u32>;
@group(0) @binding(4) var<storage, read_write> keys_out: array<u32>;
@group(0) @binding(5) var<storage, read_write> values_out: array<u32>;

fn block_id(wid: vec3<u32>, nwg: vec3<u32>) -> u32 {
    return wid.x + wid.y * nwg.x;
}

fn digit(key: u32) -> u32 {
    return (key >> p.shift) & (DIGITS - 1u);
}
