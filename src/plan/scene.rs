//! What the camera has seen of the room, for planning, in the robot's base frame at the current
//! estimate: a voxel grid over the arm's reach. Seen surfaces that are not the robot are
//! occupied (thickened along their rays); the space hidden behind them is shadow, which may be
//! solid (the far side of a box the camera sees only the front of) and is avoided like it.
//! Space a camera ray passed through before meeting its surface, or that the robot itself
//! filled in a captured configuration, is free and clears shadow. Space outside the camera's
//! view may hold anything and is avoided like shadow (unless the robot filled it). What no ray
//! reached inside the view (hidden only by the robot, which moves between captures, or beyond
//! the shadow) is unknown and not refused. A link whose hull comes within the keep-off
//! distance of an occupied, shadow or out-of-view voxel is refused. The floor is left to the
//! planner's floor test.

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d::math::Vector;
use parry3d::query::PointQuery;
use parry3d::shape::Shape;

use crate::camera::Intrinsics;
use crate::observe::DepthMap;
use crate::plan::collision::{pose, CollisionModel, Hit};

/// How the room is sampled.
#[derive(Clone, Debug)]
pub struct SceneParams {
    /// Voxel edge (m).
    pub voxel: f64,
    /// Each seen surface is taken as this thick along its ray (m).
    pub thickness: f64,
    /// Space hidden behind a seen surface is shadow this far along its ray (m): objects up to
    /// this deep behind the face the camera sees are covered.
    pub shadow: f64,
    /// Every k-th pixel in each direction.
    pub stride: usize,
    /// Points this close to the robot's own links (at the frame's joint values) are the robot,
    /// and space this close to them is free (what is there is not told apart from the robot).
    pub robot_clearance: f64,
    /// Space below the floor plus this is the floor test's (m).
    pub floor_clearance: f64,
    /// A neighbour two pixels away farther or nearer by this fraction of the depth makes a
    /// pixel an edge pixel (mixed depth, floating in mid-air): left out.
    pub edge_jump: f64,
}

impl Default for SceneParams {
    fn default() -> Self {
        Self {
            voxel: 0.04,
            thickness: 0.1,
            shadow: 0.5,
            stride: 4,
            robot_clearance: 0.03,
            floor_clearance: 0.03,
            edge_jump: 0.03,
        }
    }
}

// Ordered: a cell takes a new state only when it is higher (occupied stays occupied; a ray that
// passed through clears shadow).
const UNKNOWN: u8 = 0;
/// Outside the camera's view: nothing is known there, it may be solid.
const OUTSIDE: u8 = 1;
const SHADOW: u8 = 2;
const FREE: u8 = 3;
const OCCUPIED: u8 = 4;

fn blocked(s: u8) -> bool {
    s == OCCUPIED || s == SHADOW || s == OUTSIDE
}

/// The grid over a cube of half-width `reach` about the base.
#[derive(Clone, Debug)]
pub struct Occupancy {
    voxel: f64,
    /// Cells per axis, and the cube's lowest corner.
    n: i64,
    lo: f64,
    state: Vec<u8>,
    /// Links stay farther than this from a voxel centre that is not free (m): the planner's
    /// padding, the estimate's uncertainty, the motion between two path checks and half a
    /// voxel's diagonal.
    pub keep_off: f64,
    /// Space below this height is the floor test's.
    floor: Option<f64>,
}

impl Occupancy {
    pub fn new(voxel: f64, reach: f64, keep_off: f64, floor: Option<f64>) -> Self {
        let n = ((2.0 * reach) / voxel).ceil().max(1.0) as i64;
        Self {
            voxel,
            n,
            lo: -reach,
            state: vec![UNKNOWN; (n * n * n) as usize],
            keep_off,
            floor,
        }
    }

    fn cell(&self, p: &Point3<f64>) -> [i64; 3] {
        [p.x, p.y, p.z].map(|v| ((v - self.lo) / self.voxel).floor() as i64)
    }

    fn index(&self, c: &[i64; 3]) -> Option<usize> {
        c.iter()
            .all(|&v| v >= 0 && v < self.n)
            .then(|| ((c[2] * self.n + c[1]) * self.n + c[0]) as usize)
    }

    fn centre(&self, c: &[i64; 3]) -> Point3<f64> {
        let at = |v: i64| self.lo + (v as f64 + 0.5) * self.voxel;
        Point3::new(at(c[0]), at(c[1]), at(c[2]))
    }

    /// Where the ray `q + d·dir`, d >= 0, is inside the grid's cube: the range of d.
    fn clip(&self, q: &Point3<f64>, dir: &Vector3<f64>) -> Option<(f64, f64)> {
        let hi = self.lo + self.n as f64 * self.voxel;
        let (mut a, mut b) = (0.0f64, f64::INFINITY);
        for k in 0..3 {
            if dir[k].abs() < 1e-12 {
                if q[k] < self.lo || q[k] > hi {
                    return None;
                }
                continue;
            }
            let (t0, t1) = ((self.lo - q[k]) / dir[k], (hi - q[k]) / dir[k]);
            a = a.max(t0.min(t1));
            b = b.min(t0.max(t1));
        }
        (a <= b).then_some((a, b))
    }

    fn mark(&mut self, p: &Point3<f64>, s: u8) {
        if let Some(i) = self.index(&self.cell(p)) {
            if s > self.state[i] {
                self.state[i] = s;
            }
        }
    }

    /// Space the camera (at `t_base_camera`, intrinsics `k`) does not see, what no frame's
    /// rays could reach, is avoided like shadow: it may hold anything. Call after the frames
    /// (space a captured configuration of the robot filled stays free).
    pub fn block_outside_view(&mut self, k: &Intrinsics, t_base_camera: &Isometry3<f64>) {
        let to_camera = t_base_camera.inverse();
        let n = self.n;
        for kk in 0..n {
            for j in 0..n {
                for i in 0..n {
                    let c = [i, j, kk];
                    let Some(ix) = self.index(&c) else { continue };
                    if self.state[ix] != UNKNOWN {
                        continue;
                    }
                    let p = to_camera * self.centre(&c);
                    let seen = p.z > 0.0 && {
                        let (u, v) = k.project(p.x, p.y, p.z);
                        u >= 0.0 && v >= 0.0 && u < k.width as f64 && v < k.height as f64
                    };
                    if !seen {
                        self.state[ix] = OUTSIDE;
                    }
                }
            }
        }
    }

    /// Cells by state: (free, occupied, shadow), for reports.
    pub fn counts(&self) -> (usize, usize, usize) {
        let n = |k: u8| self.state.iter().filter(|&&s| s == k).count();
        (n(FREE), n(OCCUPIED), n(SHADOW) + n(OUTSIDE))
    }

    /// Adds what a depth frame shows, seen from `t_base_camera`, with the robot at link poses
    /// `robot`: space along each ray before its surface is free, the surface (unless it is the
    /// robot's) occupied and what lies behind it shadow, the robot's own volume free. Edge
    /// pixels (mixed depth) are left out.
    pub fn add_frame(
        &mut self,
        depth: &DepthMap,
        k: &Intrinsics,
        t_base_camera: &Isometry3<f64>,
        robot: &[Isometry3<f64>],
        collision: &CollisionModel,
        p: &SceneParams,
    ) {
        let hulls: Vec<_> = (0..robot.len())
            .filter_map(|l| {
                let h = collision.hull(l).0?;
                let t = pose(&robot[l]);
                let b = h.compute_aabb(&t);
                Some((h, t, b))
            })
            .collect();
        let c = p.robot_clearance as f32;
        let on_robot = |q: &Point3<f64>| {
            let pt = Vector::new(q.x as f32, q.y as f32, q.z as f32);
            hulls.iter().any(|(h, t, b)| {
                let near = (0..3).all(|a| pt[a] >= b.mins[a] - c && pt[a] <= b.maxs[a] + c);
                near && h.distance_to_point(t, pt, true) <= c
            })
        };
        let at = |u: usize, v: usize| depth.z[v * depth.width + u] as f64;
        let edge = |u: usize, v: usize, z: f64| {
            let (w, h) = (depth.width as i64, depth.height as i64);
            [(-2i64, 0i64), (2, 0), (0, -2), (0, 2)]
                .iter()
                .any(|&(du, dv)| {
                    let (x, y) = (u as i64 + du, v as i64 + dv);
                    if x < 0 || y < 0 || x >= w || y >= h {
                        return false;
                    }
                    let n = at(x as usize, y as usize);
                    !n.is_finite() || (n - z).abs() > p.edge_jump * z
                })
        };
        let s = p.stride.max(1);
        let half = self.voxel * 0.5;
        let mut surfaces = Vec::new();
        for v in (0..depth.height).step_by(s) {
            for u in (0..depth.width).step_by(s) {
                let z = at(u, v);
                // No depth: nothing is known along that ray.
                if !z.is_finite() || z <= 0.0 || edge(u, v, z) {
                    continue;
                }
                let (x, y) = k.ray(u as f64, v as f64);
                let ray = Vector3::new(x, y, 1.0);
                let len = ray.norm();
                // Free up to a voxel before the surface.
                let stop = z * len - self.voxel;
                let dir = t_base_camera.rotation * (ray / len);
                let eye = t_base_camera.translation.vector;
                let mut d = 0.0;
                while d < stop {
                    self.mark(&Point3::from(eye + dir * d), FREE);
                    d += half;
                }
                let surface = Point3::from(eye + dir * (z * len));
                if !on_robot(&surface) {
                    surfaces.push((surface, dir));
                }
            }
        }
        let thick = p.thickness.max(0.0);
        for (q, dir) in surfaces {
            // The part of the ray beyond the surface that crosses the grid.
            let Some((a, b)) = self.clip(&q, &dir) else {
                continue;
            };
            let mut d = a.max(0.0);
            let b = b.min(thick + p.shadow.max(0.0));
            while d <= b {
                let x = q + dir * d;
                if !self.floor.is_some_and(|f| x.z < f + p.floor_clearance) {
                    self.mark(&x, if d <= thick { OCCUPIED } else { SHADOW });
                }
                d += half;
            }
        }
        // The robot stood here: its volume is free, and so is the band around it in which
        // surfaces count as the robot's.
        for (h, t, b) in &hulls {
            let lo = self.cell(&Point3::new(
                (b.mins.x - c) as f64,
                (b.mins.y - c) as f64,
                (b.mins.z - c) as f64,
            ));
            let hi = self.cell(&Point3::new(
                (b.maxs.x + c) as f64,
                (b.maxs.y + c) as f64,
                (b.maxs.z + c) as f64,
            ));
            for i in lo[0]..=hi[0] {
                for j in lo[1]..=hi[1] {
                    for kk in lo[2]..=hi[2] {
                        let cc = [i, j, kk];
                        let q = self.centre(&cc);
                        let pt = Vector::new(q.x as f32, q.y as f32, q.z as f32);
                        if h.distance_to_point(t, pt, true) <= c {
                            if let Some(ix) = self.index(&cc) {
                                self.state[ix] = self.state[ix].max(FREE);
                            }
                        }
                    }
                }
            }
        }
    }

    /// Each link's distance to the nearest occupied or shadow voxel centre, capped at
    /// `keep_off` (links without geometry, and those resting on the floor: `keep_off`).
    pub fn clearance(&self, collision: &CollisionModel, poses: &[Isometry3<f64>]) -> Vec<f64> {
        (0..poses.len())
            .map(|l| self.link_clearance(collision, poses, l, 0.0))
            .collect()
    }

    /// The first link (at link poses `poses`) that comes nearer an occupied or shadow voxel
    /// than `keep_off`, or than `reference` gives for it (its clearance where the robot is:
    /// a move may leave a link where it already is near what was seen, never bring it closer).
    pub fn hit(
        &self,
        collision: &CollisionModel,
        poses: &[Isometry3<f64>],
        reference: Option<&[f64]>,
    ) -> Option<Hit> {
        (0..poses.len()).find_map(|l| {
            let limit = reference
                .and_then(|r| r.get(l).copied())
                .map_or(self.keep_off, |r| r.min(self.keep_off));
            let d = self.link_clearance(collision, poses, l, limit);
            (d < limit).then(|| Hit::Scene(collision.hull(l).1.to_string()))
        })
    }

    /// Link `l`'s distance to the nearest blocked voxel centre, capped at `keep_off`; the
    /// search ends at the first one nearer than `enough`.
    fn link_clearance(
        &self,
        collision: &CollisionModel,
        poses: &[Isometry3<f64>],
        l: usize,
        enough: f64,
    ) -> f64 {
        let r = self.keep_off;
        let Some(h) = collision.hull(l).0 else {
            return r;
        };
        // Links resting on the floor (the base) are the floor test's.
        if collision.on_floor(l) {
            return r;
        }
        let tp = pose(&poses[l]);
        let aabb = h.compute_aabb(&tp);
        let lo = self.cell(&Point3::new(
            aabb.mins.x as f64 - r,
            aabb.mins.y as f64 - r,
            aabb.mins.z as f64 - r,
        ));
        let hi = self.cell(&Point3::new(
            aabb.maxs.x as f64 + r,
            aabb.maxs.y as f64 + r,
            aabb.maxs.z as f64 + r,
        ));
        let mut best = r;
        for i in lo[0]..=hi[0] {
            for j in lo[1]..=hi[1] {
                for kk in lo[2]..=hi[2] {
                    let c = [i, j, kk];
                    // Beyond the grid nothing of the robot goes: not a concern.
                    let Some(ix) = self.index(&c) else { continue };
                    if !blocked(self.state[ix]) {
                        continue;
                    }
                    let q = self.centre(&c);
                    if self.floor.is_some_and(|f| q.z < f + 0.5 * self.voxel) {
                        continue;
                    }
                    let pt = Vector::new(q.x as f32, q.y as f32, q.z as f32);
                    let d = h.distance_to_point(&tp, pt, true) as f64;
                    if d < best {
                        best = d;
                        if best < enough {
                            return best;
                        }
                    }
                }
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::robot::mesh::box_mesh;
    use crate::robot::Robot;

    const URDF: &str = r#"<robot name="block">
      <link name="base"/>
      <link name="block"/>
      <joint name="fix" type="fixed"><parent link="base"/><child link="block"/></joint>
    </robot>"#;

    /// A 10 cm block as link 1 (link 0 has no geometry).
    fn block() -> CollisionModel {
        let robot = Robot::from_urdf_str(
            URDF,
            std::path::Path::new("block.urdf"),
            None,
            &Default::default(),
        )
        .unwrap();
        let meshes = vec![
            crate::robot::mesh::TriMesh::default(),
            box_mesh(&Vector3::new(0.1, 0.1, 0.1)),
        ];
        CollisionModel::new(&robot, &meshes, 0.0, None, &[])
    }

    fn intrinsics() -> Intrinsics {
        Intrinsics {
            width: 64,
            height: 48,
            fx: 50.0,
            fy: 50.0,
            cx: 32.0,
            cy: 24.0,
            skew: 0.0,
            distortion: None,
        }
    }

    /// A camera at the origin looking along +z at a wall 1 m away.
    fn wall() -> DepthMap {
        DepthMap {
            width: 64,
            height: 48,
            z: vec![1.0; 64 * 48],
        }
    }

    fn state(o: &Occupancy, x: f64, y: f64, z: f64) -> u8 {
        o.state[o.index(&o.cell(&Point3::new(x, y, z))).unwrap()]
    }

    fn at(x: f64, y: f64, z: f64) -> Vec<Isometry3<f64>> {
        vec![Isometry3::identity(), Isometry3::translation(x, y, z)]
    }

    #[test]
    fn seen_space_is_free_surfaces_occupied_and_what_they_hide_shadow() {
        let c = block();
        let mut o = Occupancy::new(0.04, 2.0, 0.05, None);
        let p = SceneParams::default();
        o.add_frame(&wall(), &intrinsics(), &Isometry3::identity(), &[], &c, &p);
        assert_eq!(state(&o, 0.0, 0.0, 0.5), FREE);
        assert_eq!(state(&o, 0.0, 0.0, 1.03), OCCUPIED);
        assert_eq!(state(&o, 0.0, 0.0, 1.3), SHADOW);
        // Beyond the shadow, and out of view: nothing known.
        assert_eq!(state(&o, 0.0, 0.0, 1.9), UNKNOWN);
        assert_eq!(state(&o, 1.5, 0.0, 0.5), UNKNOWN);
        let (free, occupied, shadow) = o.counts();
        assert!(
            free > 0 && occupied > 0 && shadow > occupied,
            "{:?}",
            o.counts()
        );
        // A link in seen free space passes; near the wall, or in what it hides, it is refused;
        // where nothing is known it passes (a fixed camera says nothing there).
        assert_eq!(o.hit(&c, &at(0.0, 0.0, 0.5), None), None);
        assert!(
            matches!(o.hit(&c, &at(0.0, 0.0, 0.92), None), Some(Hit::Scene(l)) if l == "block")
        );
        assert!(o.hit(&c, &at(0.0, 0.0, 1.3), None).is_some());
        assert_eq!(o.hit(&c, &at(0.0, 0.0, 1.95), None), None);
        // Out of view is avoided once marked so; behind the wall (in view) stays unknown.
        o.block_outside_view(&intrinsics(), &Isometry3::identity());
        assert_eq!(state(&o, 1.5, 0.0, 0.5), OUTSIDE);
        assert_eq!(state(&o, 0.0, 0.0, -0.5), OUTSIDE);
        assert_eq!(state(&o, 0.0, 0.0, 1.9), UNKNOWN);
        assert!(o.hit(&c, &at(1.5, 0.0, 0.5), None).is_some());
        // A link already near what was seen may stay as near, never come nearer.
        let here = o.clearance(&c, &at(0.0, 0.0, 0.92));
        assert!(here[1] < o.keep_off && here[0] == o.keep_off, "{here:?}");
        assert_eq!(o.hit(&c, &at(0.0, 0.0, 0.92), Some(&here)), None);
        assert_eq!(o.hit(&c, &at(0.05, 0.0, 0.92), Some(&here)), None);
        assert!(o.hit(&c, &at(0.0, 0.0, 0.95), Some(&here)).is_some());
    }

    #[test]
    fn the_robot_in_view_is_free_space_not_an_obstacle() {
        let c = block();
        // The block 0.6 m in front of the camera, its face seen at 0.55 m.
        let poses = at(0.0, 0.0, 0.6);
        let k = intrinsics();
        let mut d = wall();
        for v in 0..48 {
            for u in 0..64 {
                let (x, y) = k.ray(u as f64, v as f64);
                if (x * 0.55).abs() < 0.045 && (y * 0.55).abs() < 0.045 {
                    d.z[v * 64 + u] = 0.55;
                }
            }
        }
        let mut o = Occupancy::new(0.04, 2.0, 0.05, None);
        let p = SceneParams::default();
        o.add_frame(&d, &k, &Isometry3::identity(), &poses, &c, &p);
        assert_eq!(state(&o, 0.0, 0.0, 0.6), FREE);
        assert_eq!(state(&o, 0.0, 0.0, 0.56), FREE);
        assert_eq!(o.hit(&c, &poses, None), None);
        // The wall behind it is still seen around it.
        assert_eq!(state(&o, 0.16, 0.0, 1.03), OCCUPIED);
    }

    #[test]
    fn rays_that_leave_the_grid_and_missing_depth_mark_nothing_outside() {
        let c = block();
        let mut d = wall();
        d.z.iter_mut()
            .skip(64 * 4)
            .step_by(3)
            .for_each(|z| *z = f32::NAN);
        d.z[0] = -1.0;
        d.z[1] = 1e30;
        let mut o = Occupancy::new(0.04, 0.5, 0.05, None);
        o.add_frame(
            &d,
            &intrinsics(),
            &Isometry3::identity(),
            &[],
            &c,
            &SceneParams::default(),
        );
        // The wall is beyond a 0.5 m grid: what is inside is free, nothing occupied.
        let (free, occupied, shadow) = o.counts();
        assert!(free > 0 && occupied == 0 && shadow == 0, "{:?}", o.counts());
    }
}
