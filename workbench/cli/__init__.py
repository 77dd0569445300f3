"""Thin command-line front ends: parse options, call the library, print."""
