//! Where instancing buys nothing: meshes placed once are carried into world space at load
//! ([`carry_single_use`]) and then gathered into one mesh ([`merge_single_use`]), so that a
//! scene such as the Cornell bunny (a room and a bunny, each placed once) is traced through
//! one kd-tree over all its triangles, as Embree and Mitsuba trace one hierarchy over all
//! their shapes, rather than through one tree per mesh in turn. Meshes placed several times
//! keep their one tree and their instance records: that is what instancing saves.

use super::world::{Geometry, Placement};
use kdtrace_core::instances::InstanceError;
use kdtrace_core::{Affine, Triangle};

/// An instance as [`super::world::World::build`] takes it: mesh number, object-to-world map,
/// and what the instance adds to its mesh.
pub type Placed = (u32, Affine, Placement);

/// How many times each mesh is placed; an error names an instance whose mesh is not there.
fn uses(geometry: &[Geometry], placed: &[Placed]) -> Result<Vec<usize>, InstanceError> {
    let mut uses = vec![0usize; geometry.len()];
    for (index, &(object, _, _)) in placed.iter().enumerate() {
        *uses
            .get_mut(object as usize)
            .ok_or(InstanceError::NoSuchObject { index, object })? += 1;
    }
    Ok(uses)
}

/// Carries each mesh that is placed exactly once, and moved, into world space (its corners,
/// and its shading normals as [`super::world::World::surface`] carries them) and places it
/// unmoved: no ray then needs carrying into its space.
pub fn carry_single_use(
    mut geometry: Vec<Geometry>,
    placed: &[Placed],
) -> Result<(Vec<Geometry>, Vec<Placed>), InstanceError> {
    let uses = uses(&geometry, placed)?;
    let mut out = placed.to_vec();
    for (index, (object, to_world, _)) in out.iter_mut().enumerate() {
        if uses[*object as usize] != 1 || *to_world == Affine::IDENTITY {
            continue;
        }
        let to_object = to_world
            .inverse()
            .ok_or(InstanceError::Singular { index })?;
        // A mirroring map reverses the winding, which turns the face normal round; the shading
        // normals turn with it, as `World::surface` turns them.
        let flip = if to_world.determinant() < 0.0 {
            -1.0
        } else {
            1.0
        };
        let g = &mut geometry[*object as usize];
        for t in &mut g.triangles {
            let v = t.v.map(|p| to_world.point(p));
            *t = Triangle::new(v[0], v[1], v[2]);
        }
        for c in g.normals.iter_mut().flatten() {
            *c = c.map(|n| to_object.transpose_vector(n) * flip);
        }
        *to_world = Affine::IDENTITY;
    }
    Ok((geometry, out))
}

/// What single-use meshes must share to become one: a merged mesh has one two-sidedness and
/// either shading normals and texture coordinates on every triangle or on none, so that every
/// hit shades exactly as it did in its own mesh.
#[derive(Clone, Copy, PartialEq, Eq)]
struct Kind {
    two_sided: bool,
    normals: bool,
    uvs: bool,
}

/// Gathers the meshes that are placed once and unmoved (after [`carry_single_use`]: every
/// single-use mesh) into one mesh per [`Kind`], each placed once, unmoved, where at least two
/// share a kind. The triangles keep their mesh's order, meshes follow the placing order, and
/// an instance's material override becomes its triangles' own material, so a hit finds the
/// same triangle, material and sidedness as before. The merged instance stands where the
/// first of its meshes stood; all other instances keep their order and transforms.
pub fn merge_single_use(
    geometry: Vec<Geometry>,
    placed: &[Placed],
) -> Result<(Vec<Geometry>, Vec<Placed>), InstanceError> {
    let uses = uses(&geometry, placed)?;
    let kind_of = |&(object, to_world, placement): &Placed| {
        let g = &geometry[object as usize];
        (uses[object as usize] == 1 && to_world == Affine::IDENTITY).then_some(Kind {
            two_sided: placement.two_sided,
            normals: g.normals.is_some(),
            uvs: g.uvs.is_some(),
        })
    };
    let kinds: Vec<Option<Kind>> = placed.iter().map(kind_of).collect();
    let count = |k: Kind| kinds.iter().filter(|&&o| o == Some(k)).count();
    let merges: Vec<bool> = kinds
        .iter()
        .map(|k| k.is_some_and(|k| count(k) >= 2))
        .collect();
    if !merges.contains(&true) {
        return Ok((geometry, placed.to_vec()));
    }
    let mut slots: Vec<Option<Geometry>> = geometry.into_iter().map(Some).collect();
    let mut out_geometry = Vec::new();
    // The new number of each mesh that is not merged, given on first use.
    let mut renumbered: Vec<Option<u32>> = vec![None; slots.len()];
    let mut out = Vec::new();
    for (i, &(object, to_world, placement)) in placed.iter().enumerate() {
        if !merges[i] {
            let o = object as usize;
            let n = *renumbered[o].get_or_insert_with(|| {
                out_geometry.push(slots[o].take().expect("a mesh not merged"));
                (out_geometry.len() - 1) as u32
            });
            out.push((n, to_world, placement));
            continue;
        }
        let kind = kinds[i];
        if kinds[..i].contains(&kind) {
            continue; // merged into an earlier instance of this kind
        }
        let kind = kind.expect("a merged instance has a kind");
        let mut merged = Geometry {
            normals: kind.normals.then(Vec::new),
            uvs: kind.uvs.then(Vec::new),
            ..Geometry::default()
        };
        for (j, &(other, _, p)) in placed.iter().enumerate().skip(i) {
            if kinds[j] != Some(kind) {
                continue;
            }
            let g = slots[other as usize].take().expect("a single-use mesh");
            merged
                .material
                .extend(g.material.iter().map(|&m| p.material.unwrap_or(m)));
            merged.triangles.extend(g.triangles);
            if let (Some(all), Some(own)) = (merged.normals.as_mut(), g.normals) {
                all.extend(own);
            }
            if let (Some(all), Some(own)) = (merged.uvs.as_mut(), g.uvs) {
                all.extend(own);
            }
        }
        out_geometry.push(merged);
        let placement = Placement {
            material: None,
            two_sided: kind.two_sided,
        };
        out.push(((out_geometry.len() - 1) as u32, Affine::IDENTITY, placement));
    }
    // Meshes placed nowhere stay, so that every tree the scene named is still built.
    out_geometry.extend(slots.into_iter().flatten());
    Ok((out_geometry, out))
}
