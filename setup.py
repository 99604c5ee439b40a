from glob import glob

from setuptools import find_packages, setup

package_name = 'vsa_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(include=['vsa_ros', 'vsa_ros.*']),
    package_data={'vsa_ros': ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*')),
        ('share/' + package_name + '/launch', glob('launch/*')),
    ],
    install_requires=['setuptools', 'numba'],
    # colcon test runs pytest only when the package declares it (else unittest: "NO TESTS RAN").
    extras_require={'test': ['pytest', 'pytest-timeout', 'hypothesis', 'pyyaml']},
    zip_safe=False,
    maintainer='vsa_ros developers',
    maintainer_email='vsa_ros@example.org',
    description='qbmove VSA driver, simulator, LWPR learning and Cartesian stiffness shaping',
    license='Apache-2.0',
    python_requires='>=3.10',
    entry_points={
        'console_scripts': [
            'qbmove_driver = vsa_ros.nodes.qbmove_driver_node:main',
            'lwpr_controller = vsa_ros.nodes.lwpr_controller_node:main',
            'stiffness_shaper = vsa_ros.nodes.stiffness_shaper_node:main',
            'stiffness_estimator = vsa_ros.nodes.stiffness_estimator_node:main',
            'vsa_sim = vsa_ros.nodes.vsa_sim_node:main',
            'vsa_demo = vsa_ros.tools.demo.cli:main',
            'vsa_relearn = vsa_ros.tools.relearn:main',
            'vsa_bag_record = vsa_ros.tools.bag_record:main',
            'vsa_bag_play = vsa_ros.tools.bag_play:main',
            'vsa_shape = vsa_ros.tools.shape:main',
            'vsa_urdf = vsa_ros.tools.urdf:main',
        ],
    },
)
