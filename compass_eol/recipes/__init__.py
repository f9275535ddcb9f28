"""Recipes: the shipped ones (five_pose, fast, quick) and the loader that checks every key (docs/recipes.md).
"""
