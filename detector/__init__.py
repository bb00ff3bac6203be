"""marlguard.detector"""
