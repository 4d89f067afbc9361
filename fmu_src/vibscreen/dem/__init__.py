"""The LIGGGHTS pipeline behind the DEM force tables (see dem_tables/README.md).

configuration (config) -> meshes (geometry) -> LIGGGHTS input (input_deck) -> run, restarts
and resume (runner, ``python -m vibscreen.dem.run``) -> table, checks, Case 1 ore and
partition curves (postprocess, ``python -m vibscreen.dem.postprocess``). The table format
and its loader live in vibscreen.dem_table, the lookup in dem_catalogue, the replay in
dem_replay. compare and restitution measure what a
reduction changes.
"""
