"""marlguard.streams"""
