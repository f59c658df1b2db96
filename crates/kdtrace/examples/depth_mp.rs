//! Throwaway: the stack walk's below/above branch outcomes by depth, through two predictor
//! models (a 2-bit counter per branch, as callgrind's; gshare with a global history).
use kdtrace_core::kdtree::Counts;
use kdtrace_core::triangle::{TriangleTest, Watertight};
use kdtrace_core::{BuildOptions, Hit, KdTree, Ray, SplitMethod};
use std::path::Path;

struct Pred {
    bimodal: [u8; 2],
    hist: u32,
    table: Vec<u8>,
    bits: u32,
}

impl Pred {
    fn new(bits: u32) -> Pred {
        Pred { bimodal: [1; 2], hist: 0, table: vec![1; 1 << bits], bits }
    }
    /// (bimodal wrong, gshare wrong)
    fn branch(&mut self, addr: usize, taken: bool) -> (bool, bool) {
        let b = &mut self.bimodal[addr];
        let wb = (*b >= 2) != taken;
        *b = if taken { (*b + 1).min(3) } else { b.saturating_sub(1) };
        let mask = (1u32 << self.bits) - 1;
        let i = ((self.hist ^ (addr as u32).wrapping_mul(0x9e37_79b9)) & mask) as usize;
        let g = &mut self.table[i];
        let wg = (*g >= 2) != taken;
        *g = if taken { (*g + 1).min(3) } else { g.saturating_sub(1) };
        self.hist = (self.hist << 1 | taken as u32) & mask;
        (wb, wg)
    }
}

#[derive(Default, Clone, Copy)]
struct Row {
    steps: u64,
    below_b: u64,
    below_g: u64,
    above_b: u64,
    above_g: u64,
}

fn add(a: Row, r: &Row) -> Row {
    Row {
        steps: a.steps + r.steps,
        below_b: a.below_b + r.below_b,
        below_g: a.below_g + r.below_g,
        above_b: a.above_b + r.above_b,
        above_g: a.above_g + r.above_g,
    }
}

fn walk(tree: &KdTree, ray: &Ray, any: bool, p: &mut Pred, rows: &mut [Row], c: &mut Counts) {
    let d = ray.dir;
    let inv = [1.0 / d.x, 1.0 / d.y, 1.0 / d.z];
    let Some((t_en0, t_ex0)) = tree.bounds().clip_ray_inv(ray, inv) else {
        return;
    };
    let o = [ray.origin.x, ray.origin.y, ray.origin.z];
    let dd = [d.x, d.y, d.z];
    let t_far = t_en0.abs().max(t_ex0.abs());
    let tol: [f32; 3] = std::array::from_fn(|a| {
        if dd[a] == 0.0 {
            0.0
        } else {
            16.0 * f32::EPSILON * (o[a].abs() + dd[a].abs() * t_far)
        }
    });
    let pre = Watertight::prepare(ray);
    let mut best: Option<Hit> = None;
    let mut t_best = ray.t_max.min(f32::MAX);
    let nodes = tree.nodes();
    let mut stack: Vec<(usize, f32, f32, usize)> = Vec::new();
    let (mut cur, mut t_en, mut t_ex, mut depth) = (0usize, t_en0, t_ex0, 0usize);
    loop {
        'leaf: {
            let mut node = nodes[cur];
            while !node.is_leaf() {
                c.steps += 1;
                let axis = node.axis();
                let split = node.split();
                let below = node.below() as usize;
                let a = o[axis] + dd[axis] * t_en;
                let b = o[axis] + dd[axis] * t_ex;
                let (lo, hi) = if a < b { (a, b) } else { (b, a) };
                let all_below = hi <= split - tol[axis];
                let all_above = lo > split + tol[axis];
                let r = &mut rows[depth.min(63)];
                r.steps += 1;
                let (wb, wg) = p.branch(0, all_below);
                r.below_b += wb as u64;
                r.below_g += wg as u64;
                if !all_below {
                    let (wb, wg) = p.branch(1, all_above);
                    r.above_b += wb as u64;
                    r.above_g += wg as u64;
                }
                depth += 1;
                if all_below {
                    if node.child_is_empty(0) {
                        break 'leaf;
                    }
                    cur = below;
                } else if all_above {
                    if node.child_is_empty(1) {
                        break 'leaf;
                    }
                    cur = below + 1;
                } else {
                    let near = (dd[axis] <= 0.0) as usize;
                    let t = (split - o[axis]) * inv[axis];
                    let t = if t < t_en {
                        t_en
                    } else if t > t_ex {
                        t_ex
                    } else {
                        t
                    };
                    if node.child_is_empty(near ^ 1) {
                        if node.child_is_empty(near) {
                            break 'leaf;
                        }
                        t_ex = t;
                        cur = below + near;
                    } else if node.child_is_empty(near) {
                        t_en = t;
                        cur = below + (near ^ 1);
                    } else {
                        stack.push((below + (near ^ 1), t, t_ex, depth));
                        t_ex = t;
                        cur = below + near;
                    }
                }
                node = nodes[cur];
            }
            let (start, count) = (node.offset() as usize, node.count() as usize);
            c.leaves += 1;
            c.tests += count as u64;
            let done = if any {
                Watertight::test_leaf::<true>(&pre, ray, tree, start, count, &mut best, &mut t_best)
            } else {
                Watertight::test_leaf::<false>(&pre, ray, tree, start, count, &mut best, &mut t_best)
            };
            if done || (best.is_some() && t_best <= t_ex) {
                return;
            }
        }
        loop {
            let Some((n, a, b, dp)) = stack.pop() else {
                return;
            };
            if a <= t_best {
                (cur, t_en, t_ex, depth) = (n, a, b, dp);
                break;
            }
        }
    }
}

fn main() {
    let s = Path::new("/work/shared");
    let bits: u32 = std::env::args().nth(1).map_or(14, |a| a.parse().unwrap());
    for m in ["stanford-bunny", "sibenik", "teapot"] {
        let mo = if m == "sibenik" {
            s.join("models/sibenik/sibenik.obj")
        } else {
            s.join(format!("models/{m}.obj"))
        };
        let tris = kdtrace::mesh::load(&mo).unwrap().triangles();
        let tree = KdTree::build(&tris, &BuildOptions::new(SplitMethod::SahFull));
        for kind in ["primary", "shadow", "diffuse"] {
            let p = s.join(format!("bench/rays/closeup/{m}-{kind}.rays"));
            let rays = kdtrace::rayfile::read_rays(&p).unwrap();
            let any = kind == "shadow";
            let mut want = Counts::default();
            for r in &rays {
                if any {
                    tree.occluded_counted(r, &mut want);
                } else {
                    tree.intersect_counted(r, &mut want);
                }
            }
            let mut pred = Pred::new(bits);
            let mut rows = vec![Row::default(); 64];
            let mut got = Counts::default();
            // The second pass is counted, the predictors warmed by the first.
            for _ in 0..2 {
                rows.iter_mut().for_each(|r| *r = Row::default());
                got = Counts::default();
                for r in &rays {
                    walk(&tree, r, any, &mut pred, &mut rows, &mut got);
                }
            }
            let n = rays.len() as f64;
            println!("{m} {kind}: counts equal {} ({:?})", got == want, got);
            let tot = rows.iter().fold(Row::default(), add);
            println!(
                "  a ray: steps {:.1}, bimodal below {:.2} above {:.2}, gshare-{bits} below {:.2} above {:.2}",
                tot.steps as f64 / n,
                tot.below_b as f64 / n,
                tot.above_b as f64 / n,
                tot.below_g as f64 / n,
                tot.above_g as f64 / n
            );
            println!("  depths  steps/ray  bimodal-wrong/step  gshare-wrong/step  share-of-gshare-wrong");
            let tg = (tot.below_g + tot.above_g) as f64;
            for (lo, hi) in [(0, 4), (4, 8), (8, 12), (12, 16), (16, 20), (20, 24), (24, 32), (32, 64)] {
                let r = rows[lo..hi].iter().fold(Row::default(), add);
                if r.steps == 0 {
                    continue;
                }
                println!(
                    "  {lo:2}-{:2}  {:9.2}  {:18.3}  {:17.3}  {:8.3}",
                    hi - 1,
                    r.steps as f64 / n,
                    (r.below_b + r.above_b) as f64 / r.steps as f64,
                    (r.below_g + r.above_g) as f64 / r.steps as f64,
                    (r.below_g + r.above_g) as f64 / tg
                );
            }
        }
    }
}
