//! Vertex normals recomputed from positions, for the writers of formats that carry them (glTF,
//! OBJ, USD): a `.dms` file holds no normals, since they follow from the decoded positions.

/// Unit vertex normals of one frame: the sum of the adjacent faces' cross products (so each
/// face counts by its area), or (0, 0, 1) where that is zero (a vertex no face uses).
///
/// ```
/// let p = [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [5.0, 5.0, 5.0]];
/// let n = dms_core::io::normals::vertex_normals(&p, &[[0, 1, 2]]);
/// assert_eq!(n, [[0.0, 0.0, 1.0]; 4]);
/// ```
pub fn vertex_normals(p: &[[f32; 3]], faces: &[[u32; 3]]) -> Vec<[f32; 3]> {
    let mut n = vec![[0f64; 3]; p.len()];
    for f in faces {
        let [a, b, c] = f.map(|v| p[v as usize].map(f64::from));
        let (u, w) = ([b[0] - a[0], b[1] - a[1], b[2] - a[2]], [c[0] - a[0], c[1] - a[1], c[2] - a[2]]);
        let x = [u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]];
        for &v in f {
            for k in 0..3 {
                n[v as usize][k] += x[k];
            }
        }
    }
    n.iter()
        .map(|v| {
            let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            if len > 0.0 { v.map(|x| (x / len) as f32) } else { [0.0, 0.0, 1.0] }
        })
        .collect()
}
