//! One robot configuration as the registration sees it: observed points (camera frame) and the
//! posed model (base frame) with a KD-tree over the model points.

use nalgebra::{Point3, Vector3};

use crate::register::kdtree::KdTree;

pub struct Configuration {
    pub observed: Vec<Point3<f64>>,
    pub model_points: Vec<Point3<f64>>,
    pub model_normals: Vec<Vector3<f64>>,
    /// Link index of each model point (for the clustered covariance).
    pub model_link: Vec<u32>,
    pub(crate) tree: KdTree,
}

impl Configuration {
    pub fn new(
        observed: Vec<Point3<f64>>,
        model_points: Vec<Point3<f64>>,
        model_normals: Vec<Vector3<f64>>,
        model_link: Vec<u32>,
    ) -> Self {
        let tree = KdTree::new(&model_points);
        Self {
            observed,
            model_points,
            model_normals,
            model_link,
            tree,
        }
    }

    /// The same observation matched against only the model points of the links `keep` marks.
    pub fn with_links(self, keep: &[bool]) -> Self {
        let idx: Vec<usize> = (0..self.model_points.len())
            .filter(|&i| keep[self.model_link[i] as usize])
            .collect();
        Configuration::new(
            self.observed,
            idx.iter().map(|&i| self.model_points[i]).collect(),
            idx.iter().map(|&i| self.model_normals[i]).collect(),
            idx.iter().map(|&i| self.model_link[i]).collect(),
        )
    }

    pub(crate) fn observed_centroid(&self) -> Point3<f64> {
        centroid(&self.observed)
    }
}

pub(crate) fn centroid(p: &[Point3<f64>]) -> Point3<f64> {
    Point3::from(p.iter().fold(Vector3::zeros(), |s, q| s + q.coords) / p.len().max(1) as f64)
}
