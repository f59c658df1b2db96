//! What the renderer needs of a mesh: triangles, shading normals and materials.

use crate::mesh::{Material, Mesh, NONE};
use kdtrace_core::{Aabb, Triangle, Vec3};

/// Adjacent faces meeting at a sharper angle than this keep a crease when normals are computed:
/// a box stays a box while a tessellated curved surface is smoothed. Faces whose normals are
/// this far apart are not sampling one smooth surface.
pub const CREASE_ANGLE_DEG: f32 = 60.0;

/// A mesh prepared for shading. Triangle `i` here is triangle `i` of the mesh (and of the tree
/// built over [`Scene::triangles`]).
#[derive(Clone, Debug, Default)]
pub struct Scene {
    /// The triangles, in the mesh's order.
    pub triangles: Vec<Triangle>,
    /// Unit shading normals at each triangle's three vertices, in vertex order. May hold zero
    /// vectors for degenerate triangles; the shader then falls back to the geometric normal.
    pub normals: Vec<[Vec3; 3]>,
    /// Each triangle's index into [`Scene::materials`].
    pub material: Vec<u32>,
    /// The mesh's materials followed by the default one, which faces without a material use.
    pub materials: Vec<Material>,
}

/// The material of faces that name none: light grey with a soft highlight, so that an untextured
/// scan like the bunny shows its shape.
pub fn default_material() -> Material {
    Material {
        name: String::from("default"),
        kd: [0.58, 0.58, 0.56],
        ks: [0.18, 0.18, 0.18],
        ns: 40.0,
        ..Material::default()
    }
}

impl Scene {
    /// Triangles with flat shading and the default material.
    pub fn from_triangles(triangles: Vec<Triangle>) -> Self {
        let normals = triangles
            .iter()
            .map(|t| [t.normal().normalized(); 3])
            .map(|n| n.map(zero_unless_finite))
            .collect();
        Scene {
            material: vec![0; triangles.len()],
            triangles,
            normals,
            materials: vec![default_material()],
        }
    }

    /// The scene of a mesh.
    ///
    /// A face corner uses the mesh's normal where the face gives one (and it is a usable, non-zero
    /// vector). Other corners get a computed normal: the area-weighted average of the normals of
    /// the faces sharing that corner's position, counting only faces within [`CREASE_ANGLE_DEG`]
    /// of this one (degenerate faces count for nothing), or this face's own normal when that
    /// average is zero.
    pub fn from_mesh(mesh: &Mesh) -> Self {
        let triangles = mesh.triangles();
        let default = mesh.materials.len() as u32;
        let material = mesh
            .faces
            .iter()
            .map(|f| {
                if f.material == NONE || f.material >= default {
                    default
                } else {
                    f.material
                }
            })
            .collect();
        let mut materials = mesh.materials.clone();
        materials.push(default_material());
        let given = |i: u32| -> Option<Vec3> {
            if i == NONE {
                return None;
            }
            let n = mesh.normals.get(i as usize)?.normalized();
            n.is_finite().then_some(n)
        };
        let needs_computed = mesh
            .faces
            .iter()
            .any(|f| f.n.iter().any(|&i| given(i).is_none()));
        let computed = needs_computed.then(|| computed_normals(mesh, &triangles));
        let normals = mesh
            .faces
            .iter()
            .enumerate()
            .map(|(fi, f)| {
                std::array::from_fn(|k| {
                    given(f.n[k])
                        .unwrap_or_else(|| computed.as_ref().map_or(Vec3::ZERO, |c| c[fi][k]))
                })
            })
            .collect();
        Scene {
            triangles,
            normals,
            material,
            materials,
        }
    }
}

impl Scene {
    /// The bounding box of the triangles' vertices (empty for no triangles). Vertices with a
    /// non-finite coordinate are left out, as the tree leaves them out.
    pub fn bounds(&self) -> Aabb {
        self.triangles
            .iter()
            .flat_map(|t| t.v)
            .filter(|p| p.is_finite())
            .fold(Aabb::EMPTY, |b, p| b.union_point(p))
    }
}

fn zero_unless_finite(v: Vec3) -> Vec3 {
    if v.is_finite() { v } else { Vec3::ZERO }
}

/// Smooth normals for every corner of every face, shared through the position indices.
fn computed_normals(mesh: &Mesh, triangles: &[Triangle]) -> Vec<[Vec3; 3]> {
    // Cross products carry twice the area, which is the weight wanted.
    let weighted: Vec<Vec3> = triangles.iter().map(|t| t.normal()).collect();
    let unit: Vec<Vec3> = weighted.iter().map(|n| n.normalized()).collect();
    let adjacency = faces_by_position(mesh);
    let cos_crease = CREASE_ANGLE_DEG.to_radians().cos();
    mesh.faces
        .iter()
        .enumerate()
        .map(|(fi, f)| {
            let own = zero_unless_finite(unit[fi]);
            f.v.map(|p| {
                let mut sum = Vec3::ZERO;
                for &g in adjacency.faces_at(p) {
                    // NaN for a degenerate face fails the test: it adds nothing.
                    if unit[g as usize].dot(unit[fi]) >= cos_crease
                        && weighted[g as usize].is_finite()
                    {
                        sum = sum + weighted[g as usize];
                    }
                }
                let n = sum.normalized();
                if n.is_finite() { n } else { own }
            })
        })
        .collect()
}

/// For each position, the faces using it (compressed rows: `faces[start[p]..start[p+1]]`).
struct Adjacency {
    start: Vec<u32>,
    faces: Vec<u32>,
}

impl Adjacency {
    fn faces_at(&self, p: u32) -> &[u32] {
        let p = p as usize;
        &self.faces[self.start[p] as usize..self.start[p + 1] as usize]
    }
}

fn faces_by_position(mesh: &Mesh) -> Adjacency {
    // A face naming one position twice is listed there once, so it is not counted twice.
    let distinct = |v: [u32; 3]| {
        [
            Some(v[0]),
            (v[1] != v[0]).then_some(v[1]),
            (v[2] != v[0] && v[2] != v[1]).then_some(v[2]),
        ]
        .into_iter()
        .flatten()
    };
    let mut start = vec![0u32; mesh.positions.len() + 1];
    for f in &mesh.faces {
        for p in distinct(f.v) {
            start[p as usize + 1] += 1;
        }
    }
    for i in 1..start.len() {
        start[i] += start[i - 1];
    }
    let mut fill = start.clone();
    let mut faces = vec![0u32; start[start.len() - 1] as usize];
    for (fi, f) in mesh.faces.iter().enumerate() {
        for p in distinct(f.v) {
            faces[fill[p as usize] as usize] = fi as u32;
            fill[p as usize] += 1;
        }
    }
    Adjacency { start, faces }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::Face;

    fn face(v: [u32; 3]) -> Face {
        Face {
            v,
            n: [NONE; 3],
            t: [NONE; 3],
            material: NONE,
        }
    }

    fn mesh(positions: &[[f32; 3]], faces: &[[u32; 3]]) -> Mesh {
        Mesh {
            positions: positions.iter().map(|&p| p.into()).collect(),
            faces: faces.iter().map(|&v| face(v)).collect(),
            ..Mesh::default()
        }
    }

    fn close(a: Vec3, b: Vec3) -> bool {
        (a - b).length() < 1e-5
    }

    #[test]
    fn gentle_fold_is_smoothed_and_area_weighted() {
        // Two faces sharing the edge 0-1, tilted 20° and 25° to either side of the plane z = 0,
        // the second twice the area of the first.
        let (a, b) = (20f32.to_radians(), 25f32.to_radians());
        let m = mesh(
            &[
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, a.cos(), a.sin()],
                [0.0, -2.0 * b.cos(), 2.0 * b.sin()],
            ],
            &[[0, 1, 2], [1, 0, 3]],
        );
        let s = Scene::from_mesh(&m);
        let n0 = s.triangles[0].normal();
        let n1 = s.triangles[1].normal();
        let expected = (n0 + n1).normalized();
        assert!(close(s.normals[0][0], expected) && close(s.normals[1][1], expected));
        // The unshared corners only see their own face.
        assert!(close(s.normals[0][2], n0.normalized()));
        assert!(close(s.normals[1][2], n1.normalized()));
    }

    #[test]
    fn box_edges_stay_sharp() {
        // Two faces of a cube meeting at a right angle along the edge 0-1.
        let m = mesh(
            &[
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, -1.0],
            ],
            &[[0, 1, 2], [1, 0, 3]],
        );
        let s = Scene::from_mesh(&m);
        for k in 0..3 {
            assert!(close(s.normals[0][k], Vec3::new(0.0, 0.0, 1.0)));
            assert!(close(s.normals[1][k], Vec3::new(0.0, -1.0, 0.0)));
        }
    }

    #[test]
    fn degenerate_faces_add_nothing_and_get_no_nan() {
        let m = mesh(
            &[
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [2.0, 0.0, 0.0],
            ],
            &[[0, 1, 2], [0, 1, 3], [1, 1, 2]],
        );
        let s = Scene::from_mesh(&m);
        assert!(
            s.normals[0]
                .iter()
                .all(|&n| close(n, Vec3::new(0.0, 0.0, 1.0)))
        );
        assert!(
            s.normals[1]
                .iter()
                .chain(&s.normals[2])
                .all(|n| n.is_finite())
        );
    }

    #[test]
    fn given_normals_win_and_materials_map_to_the_default() {
        let mut m = mesh(
            &[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]],
            &[[0, 1, 2], [0, 2, 1]],
        );
        m.normals = vec![Vec3::new(0.0, 2.0, 0.0), Vec3::ZERO];
        m.faces.set(
            0,
            Face {
                n: [0, 1, NONE],
                ..m.face(0)
            },
        );
        m.faces.set(
            1,
            Face {
                material: 0,
                ..m.face(1)
            },
        );
        m.materials = vec![Material {
            name: "red".into(),
            kd: [1.0, 0.0, 0.0],
            ..Material::default()
        }];
        let s = Scene::from_mesh(&m);
        assert!(close(s.normals[0][0], Vec3::new(0.0, 1.0, 0.0)));
        // A zero given normal is unusable: computed instead (both faces are flat, opposite ways).
        assert!(close(s.normals[0][1], Vec3::new(0.0, 0.0, 1.0)));
        assert!(close(s.normals[0][2], Vec3::new(0.0, 0.0, 1.0)));
        assert!(close(s.normals[1][0], Vec3::new(0.0, 0.0, -1.0)));
        assert_eq!(s.material, vec![1, 0]);
        assert_eq!(s.materials.len(), 2);
        assert_eq!(s.materials[1], default_material());
    }
}
