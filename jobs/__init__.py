"""The sample jobs, key files and OpenJD template: installed with the package as
`tsuya.demo.jobs` (package data), written out by `tsuya demo --jobs DIR`."""
