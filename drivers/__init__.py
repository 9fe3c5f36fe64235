"""headrig.drivers"""
