"""headrig.modelers"""
