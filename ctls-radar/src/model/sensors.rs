//! The sensors' geometry the mirror rule reflects through: the line (2D)
//! or plane (3D) that best fits the receiver and the transmitters.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

use crate::case::{Case, Dimension, Point};

/// The plane (3D) or line (2D) that best fits the receiver and the
/// transmitters, as a point and a unit normal (upward in 3D).
pub(crate) fn sensors_plane(case: &Case) -> (Point, Vector3<f64>) {
    sensors_plane_of(case.dimension(), case.receiver(), case.transmitters())
}

/// [`sensors_plane`] of these sensors.
pub(crate) fn sensors_plane_of(
    dimension: Dimension,
    receiver: &Point,
    transmitters: &[Point],
) -> (Point, Vector3<f64>) {
    let sensors = || std::iter::once(receiver).chain(transmitters);
    let n = (transmitters.len() + 1) as f64;
    let c = sensors().fold(Point::zeros(), |a, q| a + q) / n;
    let mut s = Matrix3::zeros();
    for q in sensors() {
        let d = q - c;
        s += d * d.transpose();
    }
    if dimension == Dimension::Two {
        // The line's normal in the plane: the minor axis of the 2D scatter.
        let bearing = 0.5 * (2.0 * s[(0, 1)]).atan2(s[(0, 0)] - s[(1, 1)]);
        return (c, Vector3::new(-bearing.sin(), bearing.cos(), 0.0));
    }
    let eig = SymmetricEigen::new(s);
    let k = eig.eigenvalues.imin();
    let mut normal: Vector3<f64> = eig.eigenvectors.column(k).into_owned();
    if normal.z < 0.0 {
        normal = -normal;
    }
    (c, normal)
}

/// The reflection of the relative position `r` through the sensors'
/// plane (line in 2D), and the signed distance of `r` from it.
pub(crate) fn reflect(
    r: &Vector3<f64>,
    rx: &Point,
    (centre, normal): (Point, Vector3<f64>),
) -> (Vector3<f64>, f64) {
    let side = (r + rx - centre).dot(&normal);
    (r - normal * (2.0 * side), side)
}
