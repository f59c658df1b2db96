//! A mesh's triangles stored by attribute: what a face leaves out costs no bytes.
//!
//! Most meshes index only positions, or give each corner's normal and texture coordinate the
//! position's own index (every PLY file), and have no materials. A 40-byte [`Face`] per
//! triangle would carry 28 bytes of [`NONE`] or of copies: for a binary PLY the mesh would be
//! twice the file, and writing fresh memory is most of a load's time. So the position indices
//! are one array, and the normal and texture indices and the materials are stored only when
//! they say more than that.

use super::{Face, NONE};

/// The triangles of a [`Mesh`](super::Mesh), in triangle-number order, read and written as
/// [`Face`] values.
#[derive(Clone, Debug, Default)]
pub struct Faces {
    v: Vec<[u32; 3]>,
    n: Corners,
    t: Corners,
    /// Empty when every face has the default material ([`NONE`]).
    material: Vec<u32>,
}

/// One face attribute's indices, for every face.
#[derive(Clone, Debug, Default)]
enum Corners {
    /// [`NONE`] for every face.
    #[default]
    Absent,
    /// The position indices, for every face.
    Positions,
    /// Given per face.
    Own(Vec<[u32; 3]>),
}

impl Corners {
    fn get(&self, i: usize, v: [u32; 3]) -> [u32; 3] {
        match self {
            Corners::Absent => [NONE; 3],
            Corners::Positions => v,
            Corners::Own(c) => c[i],
        }
    }

    /// Makes room to store the corners of face `len` (the faces before it being `v`) if they
    /// are not what the current form says.
    fn push(&mut self, v: &[[u32; 3]], corners: [u32; 3]) {
        match self {
            Corners::Absent if corners == [NONE; 3] => {}
            Corners::Positions if corners == *v.last().expect("the face just pushed") => {}
            Corners::Own(c) => c.push(corners),
            _ => {
                let before = &v[..v.len() - 1];
                let mut own = match self {
                    Corners::Positions => before.to_vec(),
                    _ => vec![[NONE; 3]; before.len()],
                };
                own.push(corners);
                // The first face decides the compact form: "as the positions" when it can be.
                *self = if before.is_empty() && corners == v[0] {
                    Corners::Positions
                } else {
                    Corners::Own(own)
                };
            }
        }
    }
}

impl Faces {
    /// No faces.
    pub fn new() -> Self {
        Faces::default()
    }

    /// Position-index faces whose normal and texture indices are the positions' own where
    /// `normals` / `texcoords` say so (the PLY convention), [`NONE`] otherwise, without
    /// materials.
    pub fn from_positions(v: Vec<[u32; 3]>, normals: bool, texcoords: bool) -> Self {
        let by = |given| {
            if given {
                Corners::Positions
            } else {
                Corners::Absent
            }
        };
        Faces {
            v,
            n: by(normals),
            t: by(texcoords),
            material: Vec::new(),
        }
    }

    /// The number of triangles.
    pub fn len(&self) -> usize {
        self.v.len()
    }

    /// Whether there are no triangles.
    pub fn is_empty(&self) -> bool {
        self.v.is_empty()
    }

    /// Face `i`, or `None` past the end.
    pub fn get(&self, i: usize) -> Option<Face> {
        let v = *self.v.get(i)?;
        Some(Face {
            v,
            n: self.n.get(i, v),
            t: self.t.get(i, v),
            material: self.material.get(i).copied().unwrap_or(NONE),
        })
    }

    /// Face `i`. Panics past the end.
    pub fn face(&self, i: usize) -> Face {
        self.get(i)
            .unwrap_or_else(|| panic!("face {i} of {}", self.len()))
    }

    /// Every face's position indices, in triangle-number order.
    pub fn positions(&self) -> &[[u32; 3]] {
        &self.v
    }

    /// The faces in triangle-number order.
    pub fn iter(&self) -> Iter<'_> {
        Iter {
            faces: self,
            next: 0..self.len(),
        }
    }

    /// Appends a face.
    pub fn push(&mut self, f: Face) {
        self.v.push(f.v);
        self.n.push(&self.v, f.n);
        self.t.push(&self.v, f.t);
        if f.material != NONE || !self.material.is_empty() {
            self.material.resize(self.v.len() - 1, NONE);
            self.material.push(f.material);
        }
    }

    /// Replaces face `i`. Panics past the end. Rebuilds the storage: for tests and small
    /// meshes, not for a loop over a large one.
    pub fn set(&mut self, i: usize, f: Face) {
        let mut all: Vec<Face> = self.iter().collect();
        all[i] = f;
        *self = all.into_iter().collect();
    }

    /// Keeps the faces for which `keep` is true, in order.
    pub fn retain(&mut self, mut keep: impl FnMut(&Face) -> bool) {
        *self = self.iter().filter(|f| keep(f)).collect();
    }

    /// Drops the faces from `len` on.
    pub fn truncate(&mut self, len: usize) {
        self.v.truncate(len);
        for c in [&mut self.n, &mut self.t] {
            if let Corners::Own(c) = c {
                c.truncate(len);
            }
        }
        self.material.truncate(len);
    }

    /// The position-index array, for a loader to fill in place (its faces' other attributes
    /// being what [`Faces::from_positions`] says).
    pub(super) fn positions_mut(&mut self) -> &mut Vec<[u32; 3]> {
        &mut self.v
    }

    /// Every face's material, or an empty slice when all are [`NONE`].
    pub(super) fn materials_mut(&mut self) -> &mut [u32] {
        &mut self.material
    }
}

impl PartialEq for Faces {
    /// Equal when the faces are, however they are stored.
    fn eq(&self, other: &Faces) -> bool {
        self.len() == other.len() && self.iter().eq(other.iter())
    }
}

impl FromIterator<Face> for Faces {
    fn from_iter<I: IntoIterator<Item = Face>>(faces: I) -> Self {
        let mut out = Faces::new();
        out.extend(faces);
        out
    }
}

impl Extend<Face> for Faces {
    fn extend<I: IntoIterator<Item = Face>>(&mut self, faces: I) {
        let faces = faces.into_iter();
        self.v.reserve(faces.size_hint().0);
        for f in faces {
            self.push(f);
        }
    }
}

/// The faces of a [`Faces`], in triangle-number order, as values.
#[derive(Clone, Debug)]
pub struct Iter<'a> {
    faces: &'a Faces,
    next: std::ops::Range<usize>,
}

impl Iterator for Iter<'_> {
    type Item = Face;

    fn next(&mut self) -> Option<Face> {
        self.next.next().map(|i| self.faces.face(i))
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        self.next.size_hint()
    }
}

impl ExactSizeIterator for Iter<'_> {}

impl DoubleEndedIterator for Iter<'_> {
    fn next_back(&mut self) -> Option<Face> {
        self.next.next_back().map(|i| self.faces.face(i))
    }
}

impl<'a> IntoIterator for &'a Faces {
    type Item = Face;
    type IntoIter = Iter<'a>;

    fn into_iter(self) -> Iter<'a> {
        self.iter()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn face(v: [u32; 3], n: [u32; 3], t: [u32; 3], material: u32) -> Face {
        Face { v, n, t, material }
    }

    #[test]
    fn faces_read_back_as_pushed_in_every_form() {
        const X: [u32; 3] = [NONE; 3];
        let lists = [
            vec![face([0, 1, 2], X, X, NONE), face([2, 1, 0], X, X, NONE)],
            vec![
                face([0, 1, 2], [0, 1, 2], X, NONE),
                face([2, 1, 0], [2, 1, 0], [2, 1, 0], NONE),
                face([1, 1, 0], [5, 6, 7], X, 3),
                face([1, 2, 3], X, [1, 2, 3], NONE),
            ],
            vec![
                face([0, 1, 2], X, X, NONE),
                face([3, 4, 5], [3, 4, 5], X, 0),
            ],
            vec![face([0, 1, 2], [0, 1, 3], [9, 9, 9], 1)],
        ];
        for list in lists {
            let faces: Faces = list.iter().copied().collect();
            assert_eq!(faces.len(), list.len());
            assert!(faces.iter().eq(list.iter().copied()));
            assert_eq!(faces.get(list.len()), None);
            let v: Vec<[u32; 3]> = list.iter().map(|f| f.v).collect();
            assert_eq!(faces.positions(), v);
            let mut cut = faces.clone();
            cut.truncate(1);
            assert!(cut.iter().eq(list[..1].iter().copied()));
            let mut kept = faces.clone();
            kept.retain(|f| f.v[0] != 0);
            assert!(kept.iter().eq(list.iter().copied().filter(|f| f.v[0] != 0)));
            let mut changed = faces.clone();
            let new = face([7, 8, 9], [1, 1, 1], X, 2);
            changed.set(0, new);
            assert_eq!(changed.face(0), new);
            assert!(changed.iter().skip(1).eq(list.iter().copied().skip(1)));
        }
        // The compact forms hold nothing but the positions.
        let ply = Faces::from_positions(vec![[0, 1, 2], [2, 3, 0]], true, false);
        let pushed: Faces = [[0, 1, 2], [2, 3, 0]]
            .map(|v| face(v, v, X, NONE))
            .into_iter()
            .collect();
        assert_eq!(ply, pushed);
        assert!(matches!(
            (&pushed.n, &pushed.t, pushed.material.len()),
            (Corners::Positions, Corners::Absent, 0)
        ));
    }
}
