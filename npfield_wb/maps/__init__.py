"""Occupancy grids: the type, loaders (MovingAI, map_server, numpy), generators, windows, SDF."""

from npfield_wb.maps.generate import MapGeneratorConfig, generate_map
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.maps.load import load_map
from npfield_wb.maps.map_server import load_map_server
from npfield_wb.maps.movingai import MovingAIScenario, load_movingai_map, load_movingai_scenarios
from npfield_wb.maps.rectangles import merge_rectangles
from npfield_wb.maps.sdf import signed_distance_field

__all__ = [
    "MapGeneratorConfig",
    "MovingAIScenario",
    "OccupancyGrid",
    "generate_map",
    "load_map",
    "load_map_server",
    "load_movingai_map",
    "load_movingai_scenarios",
    "merge_rectangles",
    "signed_distance_field",
]
