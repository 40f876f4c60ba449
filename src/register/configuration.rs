//! One robot configuration as the registration sees it: observed points (camera frame) and the
//! posed model (base frame) with a KD-tree over the model points.

use nalgebra::{Point3, Vector3};

use crate::register::kdtree::KdTree;
use crate::register::model::LinkScrew;

pub struct Configuration {
    pub observed: Vec<Point3<f64>>,
    pub model_points: Vec<Point3<f64>>,
    pub model_normals: Vec<Vector3<f64>>,
    /// Link index of each model point (for the clustered covariance).
    pub model_link: Vec<u32>,
    /// Per link, how it moves with the extended model's joint parameters (empty: it does not).
    pub screws: Vec<Vec<LinkScrew>>,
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
            screws: Vec::new(),
            tree,
        }
    }

    /// The same configuration with the links' screws of the extended model.
    pub fn with_screws(mut self, screws: Vec<Vec<LinkScrew>>) -> Self {
        self.screws = screws;
        self
    }

    /// The KD-tree over the model points.
    pub fn tree(&self) -> &KdTree {
        &self.tree
    }

    /// The screws of link `link` (none when the link does not move with a joint parameter).
    pub fn link_screws(&self, link: u32) -> &[LinkScrew] {
        self.screws.get(link as usize).map_or(&[], Vec::as_slice)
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
        .with_screws(self.screws)
    }

    pub(crate) fn observed_centroid(&self) -> Point3<f64> {
        centroid(&self.observed)
    }
}

pub(crate) fn centroid(p: &[Point3<f64>]) -> Point3<f64> {
    Point3::from(p.iter().fold(Vector3::zeros(), |s, q| s + q.coords) / p.len().max(1) as f64)
}
