//! Per-dimension scratch buffers of the integrators, which are not generic themselves (one
//! `Explicit` steps disks or spheres): the buffers of the last dimension stepped are kept
//! and reused.

use std::any::Any;

/// A reusable buffer set of one type `T` (typically generic over the dimension), created
/// on first use and replaced when another type is asked for. Cloning gives an empty one:
/// scratch holds nothing a step does not recompute.
#[derive(Default)]
pub(crate) struct Scratch(Option<Box<dyn Any + Send>>);

impl Scratch {
    /// The buffers of type `T`, created (default) if absent or of another type.
    #[inline]
    pub fn get<T: Default + Send + 'static>(&mut self) -> &mut T {
        if !self.0.as_ref().is_some_and(|b| b.is::<T>()) {
            self.0 = Some(Box::new(T::default()));
        }
        match self.0.as_mut().and_then(|b| b.downcast_mut::<T>()) {
            Some(t) => t,
            None => unreachable!("the scratch was just set to this type"),
        }
    }
}

impl Clone for Scratch {
    fn clone(&self) -> Self {
        Scratch(None)
    }
}

impl std::fmt::Debug for Scratch {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Scratch")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_and_replaces() {
        let mut s = Scratch::default();
        s.get::<Vec<f64>>().push(1.0);
        assert_eq!(s.get::<Vec<f64>>(), &vec![1.0]);
        assert!(s.get::<Vec<u32>>().is_empty());
        assert!(s.get::<Vec<f64>>().is_empty());
        assert!(s.clone().get::<Vec<f64>>().is_empty());
        assert_eq!(format!("{s:?}"), "Scratch");
    }
}
