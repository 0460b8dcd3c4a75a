//! WGS84 geodetic coordinates, Earth-centred Earth-fixed (ECEF) metres and
//! local East-North-Up (ENU) frames: what the `geodetic` frame of the
//! command line converts through, and the height above the ellipsoid with
//! its derivatives for an altitude measured or known in that frame.
//!
//! The few formulas are written here rather than taken from a crate: the
//! altitude rows need the ellipsoid's normal and its two radii of
//! curvature at a point, which the small dependency-free crates
//! (`map_3d`, `geo3d`) do not expose, and the conversions are a dozen
//! lines. ECEF to geodetic uses Bowring's formula, iterated twice, which is
//! exact to well under a micrometre at any height a radar sees.

use nalgebra::{Matrix3, Vector3};

/// WGS84 semi-major axis (m).
pub const WGS84_A: f64 = 6_378_137.0;
/// WGS84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;

const E2: f64 = WGS84_F * (2.0 - WGS84_F);
const B: f64 = WGS84_A * (1.0 - WGS84_F);
/// Second eccentricity squared `e′² = e²/(1 − e²)`.
const EP2: f64 = E2 / (1.0 - E2);

/// A geodetic position: latitude and longitude in degrees, height above
/// the ellipsoid in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geodetic {
    /// Latitude (deg, north positive, in [−90, 90]).
    pub latitude: f64,
    /// Longitude (deg, east positive).
    pub longitude: f64,
    /// Height above the WGS84 ellipsoid (m).
    pub height: f64,
}

impl Geodetic {
    /// A position from `[lat_deg, lon_deg, h_m]`.
    pub fn new(latitude: f64, longitude: f64, height: f64) -> Self {
        Self {
            latitude,
            longitude,
            height,
        }
    }

    /// The prime-vertical radius of curvature `N` at this latitude (m).
    fn prime_vertical(sin_lat: f64) -> f64 {
        WGS84_A / (1.0 - E2 * sin_lat * sin_lat).sqrt()
    }

    /// Its ECEF coordinates (m).
    pub fn to_ecef(&self) -> Vector3<f64> {
        let (sl, cl) = self.latitude.to_radians().sin_cos();
        let (so, co) = self.longitude.to_radians().sin_cos();
        let n = Self::prime_vertical(sl);
        Vector3::new(
            (n + self.height) * cl * co,
            (n + self.height) * cl * so,
            (n * (1.0 - E2) + self.height) * sl,
        )
    }

    /// The geodetic position of an ECEF point.
    pub fn from_ecef(x: &Vector3<f64>) -> Self {
        let p = x.x.hypot(x.y);
        let longitude = x.y.atan2(x.x);
        // Bowring: the parametric latitude from the current geodetic one.
        let mut lat = x.z.atan2(p * (1.0 - E2));
        for _ in 0..2 {
            let beta = ((1.0 - WGS84_F) * lat.tan()).atan();
            let (sb, cb) = beta.sin_cos();
            lat = (x.z + EP2 * B * sb * sb * sb).atan2(p - E2 * WGS84_A * cb * cb * cb);
        }
        let (sl, cl) = lat.sin_cos();
        let n = Self::prime_vertical(sl);
        // The height along the normal, well conditioned at every latitude.
        let height = p * cl + x.z * sl - WGS84_A * WGS84_A / n;
        Self {
            latitude: lat.to_degrees(),
            longitude: longitude.to_degrees(),
            height,
        }
    }
}

/// A local East-North-Up frame: its origin and the rotation from ECEF.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Enu {
    origin: Vector3<f64>,
    /// Rows: east, north, up in ECEF.
    rotation: Matrix3<f64>,
}

/// The east, north and up unit vectors (ECEF) at a latitude and longitude.
fn axes(latitude: f64, longitude: f64) -> Matrix3<f64> {
    let (sl, cl) = latitude.to_radians().sin_cos();
    let (so, co) = longitude.to_radians().sin_cos();
    Matrix3::new(-so, co, 0.0, -sl * co, -sl * so, cl, cl * co, cl * so, sl)
}

impl Enu {
    /// The ENU frame at `origin`.
    pub fn at(origin: &Geodetic) -> Self {
        Self {
            origin: origin.to_ecef(),
            rotation: axes(origin.latitude, origin.longitude),
        }
    }

    /// The rotation from ECEF to this frame (rows east, north, up).
    pub fn rotation(&self) -> &Matrix3<f64> {
        &self.rotation
    }

    /// An ECEF point in this frame.
    pub fn from_ecef(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * (x - self.origin)
    }

    /// A point of this frame in ECEF.
    pub fn to_ecef(&self, r: &Vector3<f64>) -> Vector3<f64> {
        self.rotation.transpose() * r + self.origin
    }

    /// A geodetic position in this frame.
    pub fn from_geodetic(&self, g: &Geodetic) -> Vector3<f64> {
        self.from_ecef(&g.to_ecef())
    }

    /// A point of this frame as a geodetic position.
    pub fn to_geodetic(&self, r: &Vector3<f64>) -> Geodetic {
        Geodetic::from_ecef(&self.to_ecef(r))
    }

    /// The rotation taking vectors of this frame to `other`'s (for
    /// covariances: `C′ = R C Rᵀ`).
    pub fn rotation_to(&self, other: &Enu) -> Matrix3<f64> {
        other.rotation * self.rotation.transpose()
    }

    /// The height above the ellipsoid of a point of this frame, with its
    /// gradient and Hessian in this frame's coordinates.
    ///
    /// `∇h` is the ellipsoid normal `n` at the point's latitude and
    /// longitude; moving along the local east `e` or north `t` turns the
    /// normal at the rates `1/(N + h)` and `1/(M + h)` (the prime-vertical
    /// and meridian radii of curvature), so `∇²h = e eᵀ/(N + h) + t tᵀ/(M + h)`.
    pub fn height(&self, r: &Vector3<f64>) -> (f64, Vector3<f64>, Matrix3<f64>) {
        let g = self.to_geodetic(r);
        let local = axes(g.latitude, g.longitude) * self.rotation.transpose();
        let (east, north, up) = (
            local.row(0).transpose(),
            local.row(1).transpose(),
            local.row(2).transpose(),
        );
        let sl = g.latitude.to_radians().sin();
        let w2 = 1.0 - E2 * sl * sl;
        let n = WGS84_A / w2.sqrt();
        let m = WGS84_A * (1.0 - E2) / (w2 * w2.sqrt());
        let hess = east * east.transpose() / (n + g.height) + north * north.transpose() / (m + g.height);
        (g.height, up, hess)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// EPSG Guidance Note 7-2, method 9602 (geographic/geocentric
    /// conversions), worked example on WGS84: 53°48′33.820″N,
    /// 2°07′46.380″E, h = 73.000 m.
    fn epsg_point() -> (Geodetic, Vector3<f64>) {
        let dms = |d: f64, m: f64, s: f64| d + m / 60.0 + s / 3600.0;
        (
            Geodetic::new(dms(53.0, 48.0, 33.820), dms(2.0, 7.0, 46.380), 73.0),
            Vector3::new(3_771_793.968, 140_253.342, 5_124_304.349),
        )
    }

    #[test]
    fn geodetic_to_ecef_matches_the_epsg_example_to_a_millimetre() {
        let (g, x) = epsg_point();
        let d = g.to_ecef() - x;
        assert!(d.amax() < 1e-3, "{d:?}");
        let back = Geodetic::from_ecef(&x);
        // 1 mm is 9e-9 degrees of latitude.
        assert!((back.latitude - g.latitude).abs() < 1e-8, "{back:?}");
        assert!((back.longitude - g.longitude).abs() < 1e-8, "{back:?}");
        assert!((back.height - g.height).abs() < 1e-3, "{back:?}");
    }

    /// EPSG Guidance Note 7-2, method 9836 (geocentric/topocentric), worked
    /// example: topocentric origin 55°N 5°E h = 200 m, the point of
    /// [`epsg_point`].
    #[test]
    fn ecef_to_enu_matches_the_epsg_example_to_a_millimetre() {
        let (_, x) = epsg_point();
        let enu = Enu::at(&Geodetic::new(55.0, 5.0, 200.0));
        let r = enu.from_ecef(&x);
        let expect = Vector3::new(-189_013.869, -128_642.040, -4_220.171);
        assert!((r - expect).amax() < 1e-3, "{r:?}");
        assert!((enu.to_ecef(&r) - x).amax() < 1e-6);
    }

    #[test]
    fn poles_equator_and_round_trips() {
        let x = Geodetic::new(0.0, 0.0, 0.0).to_ecef();
        assert!((x - Vector3::new(WGS84_A, 0.0, 0.0)).amax() < 1e-9);
        let x = Geodetic::new(90.0, 0.0, 0.0).to_ecef();
        assert!((x - Vector3::new(0.0, 0.0, B)).amax() < 1e-6);
        for &(lat, lon, h) in &[
            (0.0, 0.0, 0.0),
            (89.99, 170.0, 12_000.0),
            (-45.0, -120.0, -100.0),
            (30.0, 60.0, 400_000.0),
            (-89.5, 10.0, 5.0),
        ] {
            let g = Geodetic::new(lat, lon, h);
            let back = Geodetic::from_ecef(&g.to_ecef());
            assert!((back.to_ecef() - g.to_ecef()).amax() < 1e-6, "{g:?} -> {back:?}");
        }
    }

    #[test]
    fn height_derivatives_match_finite_differences() {
        let enu = Enu::at(&Geodetic::new(48.1, 11.6, 520.0));
        let r = Vector3::new(60_000.0, -35_000.0, 9_000.0);
        let (h, g, hess) = enu.height(&r);
        let step = 1.0;
        for k in 0..3 {
            let mut d = Vector3::zeros();
            d[k] = step;
            let (hp, gp, _) = enu.height(&(r + d));
            let (hm, gm, _) = enu.height(&(r - d));
            assert!(((hp - hm) / (2.0 * step) - g[k]).abs() < 1e-8, "{k}");
            let col = (gp - gm) / (2.0 * step);
            assert!(
                (col - hess.column(k)).amax() < 1e-12,
                "{k}: {col:?} vs {:?}",
                hess.column(k)
            );
        }
        assert!(h > 9_000.0 && h < 10_000.0);
    }
}
