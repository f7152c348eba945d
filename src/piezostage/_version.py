"""The package version (a module of its own, so sub-packages can read it without importing the
package root, which imports them)."""

__version__ = "0.1.0"
