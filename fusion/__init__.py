"""headrig.fusion"""
