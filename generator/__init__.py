"""marlguard.generator"""
