//! kdtrace-core in a few lines: a mesh made in code, a tree over it, a closest hit, a shadow
//! query, and a whole image's worth of rays through the batch API.
//!
//! Run it with `cargo run --release -p kdtrace-core --example quickstart`.

use kdtrace_core::{BuildOptions, Hit, KdTree, Ray, SplitMethod, Triangle, Vec3};

/// A cube of side 1 resting on a floor: twelve triangles for the cube, two for the floor.
fn scene() -> Vec<Triangle> {
    let c = |x: f32, y: f32, z: f32| Vec3::new(x - 0.5, y, z - 0.5);
    let corners = [
        c(0.0, 0.0, 0.0),
        c(1.0, 0.0, 0.0),
        c(1.0, 1.0, 0.0),
        c(0.0, 1.0, 0.0),
        c(0.0, 0.0, 1.0),
        c(1.0, 0.0, 1.0),
        c(1.0, 1.0, 1.0),
        c(0.0, 1.0, 1.0),
    ];
    // Each face as two triangles, by corner index.
    let faces = [
        [0, 1, 2, 3],
        [5, 4, 7, 6],
        [4, 0, 3, 7],
        [1, 5, 6, 2],
        [3, 2, 6, 7],
        [4, 5, 1, 0],
    ];
    let mut tris = Vec::new();
    for [a, b, c, d] in faces {
        tris.push(Triangle::new(corners[a], corners[b], corners[c]));
        tris.push(Triangle::new(corners[a], corners[c], corners[d]));
    }
    let f = |x: f32, z: f32| Vec3::new(x, 0.0, z);
    tris.push(Triangle::new(f(-5.0, -5.0), f(5.0, -5.0), f(5.0, 5.0)));
    tris.push(Triangle::new(f(-5.0, -5.0), f(5.0, 5.0), f(-5.0, 5.0)));
    tris
}

fn main() {
    let tris = scene();
    let tree = KdTree::build(&tris, &BuildOptions::new(SplitMethod::SahFull));

    // One ray straight down onto the cube's top face (y = 1), from y = 3: t = 2.
    let down = Ray::new(Vec3::new(0.1, 3.0, 0.2), Vec3::new(0.0, -1.0, 0.0));
    let hit = tree.intersect(&down).expect("the ray meets the cube");
    println!(
        "closest hit: triangle {} at t = {} (u {}, v {})",
        hit.prim, hit.t, hit.u, hit.v
    );
    assert_eq!(hit.t, 2.0);

    // A shadow query: is the segment from a floor point to the light blocked? The segment's
    // `t_max` of 1 stops it at the light (the direction is the whole way there).
    let light = Vec3::new(0.0, 4.0, 0.0);
    let floor_point = Vec3::new(0.0, 0.0, 3.0);
    let beside = Vec3::new(0.2, 1e-3, 0.2); // just above the floor, under the cube
    for p in [floor_point, beside] {
        let shadow = Ray::segment(p, light - p, 1e-4, 1.0);
        println!("{p:?} in shadow: {}", tree.occluded(&shadow));
    }

    // A 640×480 image of camera rays in one call: answered in parallel on the current rayon
    // pool, eight coherent rays at a time where the CPU has SIMD, in the rays' own order.
    let (w, h) = (640, 480);
    let eye = Vec3::new(2.5, 2.0, 3.5);
    let rays: Vec<Ray> = (0..w * h)
        .map(|i| {
            let (x, y) = ((i % w) as f32 / w as f32, (i / w) as f32 / h as f32);
            let target = Vec3::new(x * 3.0 - 1.5, 2.0 - y * 2.5, 0.0);
            Ray::new(eye, target - eye)
        })
        .collect();
    let mut hits: Vec<Option<Hit>> = vec![None; rays.len()];
    tree.intersect_batch(&rays, &mut hits);
    let mut shadowed = vec![false; rays.len()];
    let to_light: Vec<Ray> = rays
        .iter()
        .zip(&hits)
        .map(|(r, h)| match h {
            Some(h) => {
                let p = r.at(h.t * 0.9999);
                Ray::segment(p, light - p, 1e-4, 1.0)
            }
            // A ray that hit nothing casts an empty shadow query.
            None => Ray::segment(r.origin, r.dir, 1.0, 0.0),
        })
        .collect();
    tree.occluded_batch(&to_light, &mut shadowed);
    let lit = hits
        .iter()
        .zip(&shadowed)
        .filter(|(h, s)| h.is_some() && !**s)
        .count();
    println!(
        "{} of {} camera rays hit, {} of those see the light",
        hits.iter().flatten().count(),
        rays.len(),
        lit
    );
}
