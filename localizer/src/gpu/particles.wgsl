// Particle scoring on the GPU, two passes per batch of particles:
//   draw:   one workgroup per run of points (one chunk at its level of detail, culled on the
//           CPU for one particle); each point projected, its splat resolved in the particle's
//           z-buffer by atomicMax of the inverted depth key (nearest wins, in any order);
//   reduce: one workgroup per particle; its image, holes between drawn pixels closed,
//           counted against the segmentation into per-class segmentation, rendering and
//           intersection counts (96 numbers back).
// Every step mirrors `render::draw` and `score::confusion` operation for operation.

struct Params {
    width: u32,
    height: u32,
    max_size: i32,
    distorted: u32,
    fx: f32,
    fy: f32,
    cx: f32,        // principal point + 0.5 (pixel edges)
    cy: f32,
    near_m: f32,
    max_range_m: f32,
    key_scale: f32, // depth steps per metre
    run_count: u32,
    k1: f32,
    k2: f32,
    p1: f32,
    p2: f32,
    k3: f32,
    groups_x: u32,  // workgroups per row of the draw dispatch
    unlabeled: u32,
    ignored: u32,
    widest_r2: f32, // the frustum's widest ray (`render::widest_ray_r2`)
};

// A particle's camera in the view frame: its axes (x right, y down, z forward) and centre.
struct Pose {
    ax: vec4<f32>,
    ay: vec4<f32>,
    az: vec4<f32>,
    center: vec4<f32>,
};

// Points [start, end) drawn for particle `particle`, splats `size_scale / z` pixels wide.
struct Run {
    particle: u32,
    start: u32,
    end: u32,
    size_scale: f32,
};

const CLASS_SLOTS: u32 = 32u;
const SHIFT: f32 = 1048576.0;

@group(0) @binding(0) var<uniform> params: Params;
// x, y, z (f32 bits) and class (low byte; bit 8 set on the ground) of each point of the view.
@group(0) @binding(1) var<storage, read> points: array<vec4<u32>>;
@group(0) @binding(2) var<storage, read> poses: array<Pose>;
@group(0) @binding(3) var<storage, read> runs: array<Run>;
@group(0) @binding(4) var<storage, read_write> zbuffer: array<atomic<u32>>;

// floor(x) exactly as the CPU computes it (shift, truncate, shift back).
fn floor_i32(x: f32) -> i32 {
    return i32(clamp(x, -SHIFT, SHIFT) + SHIFT) - 1048576;
}

@compute @workgroup_size(64)
fn draw(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) lane: u32) {
    let r = group.y * params.groups_x + group.x;
    if (r >= params.run_count) {
        return;
    }
    let run = runs[r];
    let pose = poses[run.particle];
    let w = i32(params.width);
    let h = i32(params.height);
    let image = run.particle * params.width * params.height;
    for (var i = run.start + lane; i < run.end; i += 64u) {
        let p = points[i];
        let rel = vec3<f32>(
            bitcast<f32>(p.x) - pose.center.x,
            bitcast<f32>(p.y) - pose.center.y,
            bitcast<f32>(p.z) - pose.center.z,
        );
        let z = pose.az.x * rel.x + pose.az.y * rel.y + pose.az.z * rel.z;
        if (!(z > params.near_m && z <= params.max_range_m)) {
            continue;
        }
        // (Division is exact on lavapipe; a GPU whose reciprocal is an ulp off may flip a
        // rare pixel on an edge. A Newton step does not help: WGSL's fma need not be fused.)
        let inv_z = 1.0 / z;
        var x = (pose.ax.x * rel.x + pose.ax.y * rel.y + pose.ax.z * rel.z) * inv_z;
        var y = (pose.ay.x * rel.x + pose.ay.y * rel.y + pose.ay.z * rel.z) * inv_z;
        if (params.distorted != 0u) {
            let r2 = x * x + y * y;
            // A ray wider than the frustum's widest, which the lens model may fold back into
            // the image, is not drawn.
            if (!(r2 <= params.widest_r2)) {
                continue;
            }
            let radial = 1.0 + r2 * (params.k1 + r2 * (params.k2 + r2 * params.k3));
            let xd = x * radial + 2.0 * params.p1 * x * y + params.p2 * (r2 + 2.0 * x * x);
            let yd = y * radial + params.p1 * (r2 + 2.0 * y * y) + 2.0 * params.p2 * x * y;
            x = xd;
            y = yd;
        }
        // A point on the ground (bit 8 of its word) is foreshortened by the sine of the ray's
        // depression: its splat is that much shorter than wide.
        let flat = f32((p.w >> 8u) & 1u);
        let sine = min(max(-rel.z * inv_z, 0.0), 1.0);
        let tall = 1.0 - flat * (1.0 - sine);
        // The splat: the pixels whose centres lie in the point's footprint.
        let size_px = run.size_scale * inv_z;
        let half_w = 0.5 * min(size_px, f32(params.max_size));
        let half_h = half_w * tall;
        let xe = params.fx * x + params.cx;
        let ye = params.fy * y + params.cy;
        let u0 = floor_i32(xe - half_w + 0.5);
        let v0 = floor_i32(ye - half_h + 0.5);
        let size = max(floor_i32(xe + half_w - 0.5) - u0 + 1, 0);
        let rows = max(floor_i32(ye + half_h - 0.5) - v0 + 1, 0);
        if (size == 0 || rows == 0 || u0 + size <= 0 || u0 >= w || v0 + rows <= 0 || v0 >= h) {
            continue;
        }
        let point_class = p.w & 0xFFu;
        let key = (min(u32(z * params.key_scale), 0xFFFFFFu) << 8u) | point_class;
        let inverted = ~key;
        for (var v = max(v0, 0); v < min(v0 + rows, h); v += 1) {
            let row = image + u32(v * w);
            for (var u = max(u0, 0); u < min(u0 + size, w); u += 1) {
                atomicMax(&zbuffer[row + u32(u)], inverted);
            }
        }
    }
}

@group(0) @binding(5) var<storage, read> segmentation: array<u32>;
@group(0) @binding(6) var<storage, read> rendered: array<u32>;
@group(0) @binding(7) var<storage, read_write> counts: array<u32>;

// Per class: segmentation pixels, rendered pixels (on scored pixels), intersection.
var<workgroup> tally: array<atomic<u32>, 96>;

// The inverted key of pixel (u, v) of the image at `image` (0 where empty or outside).
fn key_at(image: u32, u: i32, v: i32) -> u32 {
    if (u < 0 || v < 0 || u >= i32(params.width) || v >= i32(params.height)) {
        return 0u;
    }
    return rendered[image + u32(v) * params.width + u32(u)];
}

// A pixel's inverted key `c` after one pass of `render::fill_holes`, given its eight
// neighbours' `n` (left, right, above, below, then the diagonals in opposite pairs): its own
// where drawn, or where it is empty but both neighbours of an opposite pair are drawn, its
// nearest neighbour's (the largest inverted key); 0 where empty.
fn closed(c: u32, n: array<u32, 8>) -> u32 {
    if (c != 0u) {
        return c;
    }
    let between = (n[0] != 0u && n[1] != 0u) || (n[2] != 0u && n[3] != 0u)
        || (n[4] != 0u && n[5] != 0u) || (n[6] != 0u && n[7] != 0u);
    if (!between) {
        return 0u;
    }
    var nearest = 0u;
    for (var k = 0; k < 8; k += 1) {
        nearest = max(nearest, n[k]);
    }
    return nearest;
}

const DU = array<i32, 8>(-1, 1, 0, 0, -1, 1, 1, -1);
const DV = array<i32, 8>(0, 0, -1, 1, -1, 1, -1, 1);

// Pixel (u, v) of the image at `image` after the first pass of the hole filling (0 where
// empty or outside).
fn filled_once(image: u32, u: i32, v: i32) -> u32 {
    if (u < 0 || v < 0 || u >= i32(params.width) || v >= i32(params.height)) {
        return 0u;
    }
    var n: array<u32, 8>;
    for (var k = 0; k < 8; k += 1) {
        n[k] = key_at(image, u + DU[k], v + DV[k]);
    }
    return closed(key_at(image, u, v), n);
}

// The inverted key of pixel `i` of the image at `image` after the hole filling's two passes
// (`render::fill_holes`), 0 where empty.
fn filled(image: u32, i: u32) -> u32 {
    let u = i32(i % params.width);
    let v = i32(i / params.width);
    let c = filled_once(image, u, v);
    if (c != 0u) {
        return c;
    }
    var n: array<u32, 8>;
    for (var k = 0; k < 8; k += 1) {
        n[k] = filled_once(image, u + DU[k], v + DV[k]);
    }
    return closed(0u, n);
}

@compute @workgroup_size(256)
fn reduce(@builtin(workgroup_id) group: vec3<u32>, @builtin(local_invocation_index) lane: u32) {
    let particle = group.x;
    if (lane < 3u * CLASS_SLOTS) {
        atomicStore(&tally[lane], 0u);
    }
    workgroupBarrier();
    let n = params.width * params.height;
    let image = particle * n;
    for (var i = lane; i < n; i += 256u) {
        let s = segmentation[i];
        if (s == params.ignored) {
            continue;
        }
        atomicAdd(&tally[s], 1u);
        let stored = filled(image, i);
        if (stored == 0u) {
            continue;
        }
        let r = (~stored) & 0xFFu;
        if (r < CLASS_SLOTS && r != params.unlabeled) {
            atomicAdd(&tally[CLASS_SLOTS + r], 1u);
            if (r == s) {
                atomicAdd(&tally[2u * CLASS_SLOTS + s], 1u);
            }
        }
    }
    workgroupBarrier();
    if (lane < 3u * CLASS_SLOTS) {
        counts[particle * 3u * CLASS_SLOTS + lane] = atomicLoad(&tally[lane]);
    }
}
