// Which of the tiles in a splat's box its alpha >= threshold ellipse reaches.
// The box (mean ± radius) holds the ellipse's bounding rectangle; for a
// rotated or elongated splat most of the box's tiles lie outside the ellipse,
// and every pixel there would skip the splat (alpha < threshold) in both
// compositing passes. Binning only the tiles the ellipse reaches leaves the
// image and gradients as they were and takes those pairs out of the
// compositing loops, the sort and the backward. src/splat/reference.rs has
// the f64 twin (`Projected::reaches`).

// q = 2 sigma = a dx² + 2 b dx dy + c dy² at which a splat of `opacity`
// falls below `threshold` (the extent of the box, squared), with a margin
// for f32 rounding; infinite when there is no threshold, so every tile of
// the box is kept as before.
fn cover_limit(opacity: f32, threshold: f32) -> f32 {
    if !(threshold > 0.0) {
        return 3.0e38;
    }
    let extent = min(3.33, sqrt(2.0 * log(opacity / threshold)));
    return extent * extent * 1.0001 + 1.0e-3;
}

// min over t in [lo, hi] of a f² + 2 b f t + c t²: the quadratic along one
// edge of the box of offsets, at its vertex clamped to the edge (c > 0).
fn edge_min(f: f32, lo: f32, hi: f32, a: f32, b: f32, c: f32) -> f32 {
    let t = clamp(-b * f / c, lo, hi);
    return a * f * f + 2.0 * b * f * t + c * t * t;
}

// Whether the ellipse q <= limit of a splat centred at `mean2d` with conic
// (a, b, c) reaches a pixel centre of tile `tile`: the minimum of the convex
// quadratic over the rectangle of offsets mean - centre is 0 inside it and
// otherwise on one of its four edges.
fn tile_reached(mean2d: vec2<f32>, conic: vec3<f32>, limit: f32, tile: vec2<u32>) -> bool {
    let origin = vec2<f32>(tile * 16u);
    let lo = mean2d - (origin + 15.5);
    let hi = mean2d - (origin + 0.5);
    if all(lo <= vec2<f32>(0.0)) && all(hi >= vec2<f32>(0.0)) {
        return true;
    }
    let a = conic.x;
    let b = conic.y;
    let c = conic.z;
    let q = min(
        min(edge_min(lo.x, lo.y, hi.y, a, b, c), edge_min(hi.x, lo.y, hi.y, a, b, c)),
        min(edge_min(lo.y, lo.x, hi.x, c, b, a), edge_min(hi.y, lo.x, hi.x, c, b, a)),
    );
    return q <= limit;
}
